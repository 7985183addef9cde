import { useState } from "react";
import { useTranslation } from "react-i18next";
import { Link } from "react-router-dom";
import type { TrialRead } from "../api/client";
import { useProtocols } from "../api/queries";
import { fmtNum } from "../format";

/** How many declared metrics show by default (the rest are behind the column chooser). */
const DEFAULT_METRICS = 3;

/** The session's trials: a few key columns with their declared labels and units. */
export default function TrialTable({
  trials,
  total,
  kind,
}: {
  trials: TrialRead[];
  total: number;
  kind?: string;
}) {
  const { t } = useTranslation();
  const protocols = useProtocols();
  const declaredList = protocols.data?.data.find((p) => p.kind === kind)?.metrics ?? [];
  const declared = new Map(declaredList.map((m) => [m.name, m]));
  const header = (name: string) => {
    const m = declared.get(name);
    return m ? (m.unit && m.unit !== "1" ? `${m.label}, ${m.unit}` : m.label) : name;
  };
  const sorted = [...trials].sort((a, b) => a.index - b.index);
  const present = new Set(sorted.flatMap((x) => Object.keys(x.metrics ?? {})));
  // declared order first, then anything undeclared
  const metrics = [
    ...declaredList.map((m) => m.name).filter((n) => present.has(n)),
    ...[...present].filter((n) => !declared.has(n)),
  ];
  const keyMetrics = [
    ...metrics.filter((n) => declared.get(n)?.role === "mean_pulse_width"),
    ...metrics.filter((n) => !declared.get(n)?.role),
  ].slice(0, DEFAULT_METRICS);
  const [chosen, setChosen] = useState<string[] | null>(null);
  const shown = (chosen ?? keyMetrics).filter((n) => metrics.includes(n));
  const unit = sorted.find((x) => x.error_unit)?.error_unit ?? "";
  const toggle = (name: string) =>
    setChosen((old) => {
      const cur = old ?? keyMetrics;
      return cur.includes(name) ? cur.filter((n) => n !== name) : [...cur, name];
    });
  return (
    <section className="card" aria-labelledby="trials-title">
      <h2 id="trials-title">{t("trials.title", { done: sorted.length, total })}</h2>
      {sorted.length === 0 ? (
        <p className="muted">{t("trials.none")}</p>
      ) : protocols.isPending ? (
        <p className="page-status">{t("trials.loading")}</p>
      ) : (
        <>
          <details className="fold column-chooser" data-testid="column-chooser">
            <summary>{t("trials.columns", { shown: shown.length, all: metrics.length })}</summary>
            <fieldset>
              <legend className="sr-only">{t("trials.columnsLegend")}</legend>
              {metrics.map((m) => (
                <label key={m} className="check">
                  <input
                    type="checkbox"
                    checked={shown.includes(m)}
                    onChange={() => toggle(m)}
                    data-testid={`column-${m}`}
                  />
                  {header(m)}
                </label>
              ))}
            </fieldset>
          </details>
          <div className="scroll-x">
            <table className="table" data-testid="trial-table">
              <thead>
                <tr>
                  <th scope="col">{t("trials.trial")}</th>
                  <th scope="col">{t("trials.kind")}</th>
                  <th scope="col">{t("trials.task")}</th>
                  <th scope="col" className="num">
                    {unit ? t("trials.rmsUnit", { unit }) : t("trials.rms")}
                  </th>
                  {shown.map((m) => (
                    <th scope="col" key={`m-${m}`} className="num metric" title={declared.get(m)?.meaning || m}>
                      {header(m)}
                    </th>
                  ))}
                </tr>
              </thead>
              <tbody>
                {sorted.map((x) => (
                  <tr key={x.id} data-testid="trial-row">
                    <td>
                      <Link
                        to={`/sessions/${x.session_id}/trials/${x.index}`}
                        aria-label={t("trials.details", { n: x.index + 1 })}
                      >
                        {x.index + 1}
                      </Link>
                    </td>
                    <td data-testid="trial-kind">{x.label}</td>
                    <td>{x.task}</td>
                    <td className="num" data-testid="trial-rms">
                      {fmtNum(x.rms_error, 4)}
                    </td>
                    {shown.map((m) => (
                      <td className="num metric" key={`m-${m}`}>
                        {fmtNum(x.metrics?.[m], 3)}
                      </td>
                    ))}
                  </tr>
                ))}
              </tbody>
            </table>
          </div>
        </>
      )}
    </section>
  );
}
