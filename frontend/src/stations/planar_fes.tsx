// planar_fes (paper 003, planar): ILC convergence (RMS by trial), the pulse width of every
// assisted trial overlaid (Fig. 10), the joint angles against their references (Fig. 9),
// and the unassisted errors at the start and end of the session.
import i18n from "../i18n";
import { useParams } from "react-router-dom";
import type { LiveFrame, TrialSamples } from "../api/queries";
import { useTrials, useTrialsSamples } from "../api/queries";
import LineChart from "../components/LineChart";
import type { StationView } from "./index";
import { SeriesLegend, type XYSeries } from "./XYPlot";

const PALETTE = ["#0b5cad", "#2f855a", "#b3261e", "#6b46c1", "#b7791f", "#2c7a7b", "#97266d"];
const DEG = 180 / Math.PI;

/** A small SVG time plot with several series on shared, independent x and y scales. */
function MultiLine({
  series,
  xLabel,
  yLabel,
  testId,
  ariaLabel,
}: {
  series: XYSeries[];
  xLabel: string;
  yLabel: string;
  testId: string;
  ariaLabel: string;
}) {
  const w = 520;
  const h = 200;
  const pad = { l: 48, r: 8, t: 8, b: 28 };
  const xs = series.flatMap((s) => s.xs).filter(Number.isFinite);
  const ys = series.flatMap((s) => s.ys).filter(Number.isFinite);
  const [x0, x1] = xs.length ? [Math.min(...xs), Math.max(...xs)] : [0, 1];
  let [y0, y1] = ys.length ? [Math.min(...ys), Math.max(...ys)] : [0, 1];
  if (y1 - y0 < 1e-9) [y0, y1] = [y0 - 1, y1 + 1];
  const px = (x: number) => pad.l + ((x - x0) / Math.max(x1 - x0, 1e-9)) * (w - pad.l - pad.r);
  const py = (y: number) => h - pad.b - ((y - y0) / (y1 - y0)) * (h - pad.t - pad.b);
  return (
    <figure className="chart" aria-label={ariaLabel} data-testid={testId}>
      <svg className="multi-line" viewBox={`0 0 ${w} ${h}`} width="100%" role="img" aria-label={ariaLabel}>
        <rect x={pad.l} y={pad.t} width={w - pad.l - pad.r} height={h - pad.t - pad.b} fill="none" stroke="#e4e7eb" />
        <text x={pad.l} y={h - 6} fontSize="11">{x0.toFixed(1)}</text>
        <text x={w - pad.r} y={h - 6} fontSize="11" textAnchor="end">{x1.toFixed(1)}</text>
        <text x={(w + pad.l) / 2} y={h - 6} fontSize="11" textAnchor="middle">{xLabel}</text>
        <text x={pad.l - 4} y={pad.t + 10} fontSize="11" textAnchor="end">{y1.toFixed(0)}</text>
        <text x={pad.l - 4} y={h - pad.b} fontSize="11" textAnchor="end">{y0.toFixed(0)}</text>
        <text x={12} y={(h - pad.b + pad.t) / 2} fontSize="11" textAnchor="middle" transform={`rotate(-90 12 ${(h - pad.b + pad.t) / 2})`}>{yLabel}</text>
        {series.map((s) => (
          <polyline
            key={s.label}
            fill="none"
            stroke={s.color}
            strokeWidth={1.5}
            strokeDasharray={s.dashed ? "4 3" : undefined}
            points={s.xs
              .map((x, i) => [x, s.ys[i] ?? Number.NaN] as const)
              .filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y))
              .map(([x, y]) => `${px(x).toFixed(1)},${py(y).toFixed(1)}`)
              .join(" ")}
          />
        ))}
      </svg>
      <SeriesLegend series={series} className="legend" />
    </figure>
  );
}

function Angles({ samples }: { samples: TrialSamples }) {
  const col = (k: string) => samples.columns[k] ?? [];
  const t = col("t");
  const deg = (k: string) => col(k).map((v) => v * DEG);
  return (
    <div className="grid two" data-testid="planar-fes-angles">
      <MultiLine
        testId="planar-fes-shoulder"
        ariaLabel={i18n.t("planarFes.shoulderLabel")}
        xLabel={i18n.t("live.timeAxis")}
        yLabel={i18n.t("planarFes.shoulderAxis")}
        series={[
          { label: i18n.t("plots.reference"), xs: t, ys: deg("shoulder_ref"), color: "#9aa5b1", dashed: true },
          { label: i18n.t("plots.measured"), xs: t, ys: deg("shoulder"), color: "#0b5cad" },
        ]}
      />
      <MultiLine
        testId="planar-fes-elbow"
        ariaLabel={i18n.t("planarFes.elbowLabel")}
        xLabel={i18n.t("live.timeAxis")}
        yLabel={i18n.t("planarFes.elbowAxis")}
        series={[
          { label: i18n.t("plots.reference"), xs: t, ys: deg("elbow_ref"), color: "#9aa5b1", dashed: true },
          { label: i18n.t("planarFes.ilcReference"), xs: t, ys: deg("ilc_v"), color: "#b7791f", dashed: true },
          { label: i18n.t("plots.measured"), xs: t, ys: deg("elbow"), color: "#0b5cad" },
        ]}
      />
    </div>
  );
}

function SessionPlots({ sessionId }: { sessionId: number }) {
  const trials = useTrials(sessionId);
  const all = trials.data?.data ?? [];
  const assisted = all.filter((t) => t.label === "assisted");
  const overlays = useTrialsSamples(
    sessionId,
    assisted.map((t) => t.index),
    600,
  );
  const unassisted = all.filter((t) => t.label === "unassisted");
  const block = (b: number) =>
    unassisted.filter((t) => (t.metrics?.unassisted_block ?? -1) === b).map((t) => t.rms_error);
  const mean = (v: number[]) => (v.length ? v.reduce((a, b) => a + b, 0) / v.length : Number.NaN);
  const start = block(0);
  const end = block(1);
  const pw: XYSeries[] = [];
  overlays.forEach((q, k) => {
    const trial = assisted[k];
    if (q.data === undefined || trial === undefined) return;
    pw.push({
      label: i18n.t("plots.trialN", { n: trial.index + 1 }),
      xs: q.data.columns.t ?? [],
      ys: q.data.columns.pw_triceps_us ?? [],
      color: PALETTE[pw.length % PALETTE.length] ?? "#0b5cad",
    });
  });
  return (
    <div className="stack" data-testid="planar-fes-session">
      <LineChart
        testId="planar-fes-convergence"
        ariaLabel={i18n.t("planarFes.convergenceLabel")}
        xs={assisted.map((t) => t.index + 1)}
        ys={assisted.map((t) => t.rms_error)}
        xLabel={i18n.t("live.trialAxis")}
        yLabel={i18n.t("planarFes.rmsAxis")}
        seriesLabel={i18n.t("planarFes.assistedTrials")}
        color="#b3261e"
        height={180}
        points
        integerX
      />
      {pw.length > 0 && (
        <MultiLine
          testId="planar-fes-pulse-widths"
          ariaLabel={i18n.t("planarFes.pwTrialsLabel")}
          xLabel={i18n.t("live.timeAxis")}
          yLabel={i18n.t("planarFes.pwAxis")}
          series={pw}
        />
      )}
      <table className="table compact" data-testid="planar-fes-unassisted">
        <caption>{i18n.t("planarFes.unassisted")}</caption>
        <tbody>
          <tr>
            <th scope="row">{i18n.t("unassisted.startOfSession")}</th>
            <td className="num">{Number.isFinite(mean(start)) ? i18n.t("plots.mm", { value: mean(start).toFixed(1) }) : "–"}</td>
          </tr>
          <tr>
            <th scope="row">{i18n.t("unassisted.endOfSession")}</th>
            <td className="num">{Number.isFinite(mean(end)) ? i18n.t("plots.mm", { value: mean(end).toFixed(1) }) : "–"}</td>
          </tr>
        </tbody>
      </table>
    </div>
  );
}

function TrialExtra({ samples }: { samples: TrialSamples }) {
  const params = useParams();
  const sessionId = Number(params.id);
  const isometric = (samples.columns.torque_measured_nm ?? []).some((v) => v !== 0);
  return (
    <div className="stack">
      {isometric ? (
        <MultiLine
          testId="planar-fes-identification"
          ariaLabel={i18n.t("planarFes.identificationLabel")}
          xLabel={i18n.t("live.timeAxis")}
          yLabel={i18n.t("planarFes.identificationAxis")}
          series={[
            { label: i18n.t("planarFes.pwAxis"), xs: samples.columns.t ?? [], ys: samples.columns.pw_triceps_us ?? [], color: "#0b5cad" },
            {
              label: i18n.t("planarFes.torque"),
              xs: samples.columns.t ?? [],
              ys: (samples.columns.torque_measured_nm ?? []).map((v) => 30 * v),
              color: "#b3261e",
            },
          ]}
        />
      ) : (
        <Angles samples={samples} />
      )}
      {Number.isFinite(sessionId) && <SessionPlots sessionId={sessionId} />}
    </div>
  );
}

function LiveExtra({ frames }: { frames: LiveFrame[] }) {
  return (
    <LineChart
      testId="live-planar-fes-pw"
      ariaLabel={i18n.t("planarFes.pwLabel")}
      xs={frames.map((f) => f.t)}
      ys={frames.map((f) => f.commands?.pw_triceps_us ?? Number.NaN)}
      xLabel={i18n.t("live.timeAxis")}
      yLabel={i18n.t("planarFes.pwAxis")}
      seriesLabel={i18n.t("planarFes.triceps")}
      color="#0b5cad"
      height={160}
    />
  );
}

export const planarFesView: StationView = { LiveExtra, TrialExtra };
