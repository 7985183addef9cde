import { useEffect, useRef } from "react";
import { useTranslation } from "react-i18next";
import uPlot from "uplot";
import type { AssessmentRead, InstrumentInfo } from "../../api/clinical";
import { instrumentName } from "../../format";

/** Totals over time for one instrument, with baseline + MCID drawn as a dashed line. */
export default function TotalsChart({ info, rows }: { info: InstrumentInfo; rows: AssessmentRead[] }) {
  const holder = useRef<HTMLDivElement>(null);
  const { t } = useTranslation();
  const sorted = [...rows].sort((a, b) => a.assessed_on.localeCompare(b.assessed_on));
  const xs = sorted.map((r) => Date.parse(`${r.assessed_on}T00:00:00Z`) / 1000);
  const ys = sorted.map((r) => r.total);
  const baseline = sorted.find((r) => r.phase === "baseline") ?? sorted[0];
  const target = baseline ? Math.min(info.max_total, baseline.total + info.mcid) : null;
  const key = JSON.stringify([xs, ys, target]);

  useEffect(() => {
    const el = holder.current;
    if (!el || xs.length === 0) return;
    const data: uPlot.AlignedData = [xs, ys, xs.map(() => target)];
    const u = new uPlot(
      {
        width: Math.max(240, el.clientWidth),
        height: 220,
        // assessment dates are calendar days (stored at 00:00 UTC): shown as such in any zone
        tzDate: (ts) => uPlot.tzDate(new Date(ts * 1e3), "Etc/UTC"),
        scales: { y: { range: [0, info.max_total] } },
        axes: [{ stroke: "#1f2933" }, { label: t("totals.axis"), stroke: "#1f2933", size: 50 }],
        series: [
          { label: t("totals.date") },
          { label: t("totals.series", { name: instrumentName(info.instrument) }), stroke: "#1d4ed8", width: 2, points: { show: true, size: 7 } },
          { label: t("totals.mcid", { mcid: info.mcid }), stroke: "#b45309", dash: [6, 4], width: 1.5, points: { show: false } },
        ],
      },
      data,
      el,
    );
    const ro = new ResizeObserver(() => u.setSize({ width: Math.max(240, el.clientWidth), height: 220 }));
    ro.observe(el);
    return () => {
      ro.disconnect();
      u.destroy();
    };
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [key]);

  if (rows.length === 0) return <p className="hint">{t("totals.none", { name: instrumentName(info.instrument) })}</p>;
  const last = sorted[sorted.length - 1];
  const change = baseline && last ? last.total - baseline.total : 0;
  return (
    <figure className="chart" aria-label={t("totals.label", { title: info.title })}>
      <div ref={holder} data-testid={`chart-${info.instrument}`} data-points={xs.length} />
      <figcaption>
        {t(Math.abs(change) >= info.mcid ? "totals.passes" : "totals.below", {
          title: info.title,
          change: `${change >= 0 ? "+" : ""}${change}`,
          mcid: info.mcid,
        })}
      </figcaption>
    </figure>
  );
}
