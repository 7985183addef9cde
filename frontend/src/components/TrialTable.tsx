import { Link } from "react-router-dom";
import type { TrialRead } from "../api/client";
import { useProtocols } from "../api/queries";
import { fmtNum } from "../format";

/** The session's trials; metric headers are the labels and units the station kind declares. */
export default function TrialTable({
  trials,
  total,
  kind,
}: {
  trials: TrialRead[];
  total: number;
  kind?: string;
}) {
  const protocols = useProtocols();
  const declared = new Map(
    (protocols.data?.data.find((p) => p.kind === kind)?.metrics ?? []).map((m) => [m.name, m]),
  );
  const header = (name: string) => {
    const m = declared.get(name);
    return m ? (m.unit && m.unit !== "1" ? `${m.label}, ${m.unit}` : m.label) : name;
  };
  const sorted = [...trials].sort((a, b) => a.index - b.index);
  const joints = [...new Set(sorted.flatMap((t) => Object.keys(t.joint_rms_error ?? {})))];
  const metrics = [...new Set(sorted.flatMap((t) => Object.keys(t.metrics ?? {})))];
  const unit = sorted.find((t) => t.error_unit)?.error_unit ?? "";
  const inUnit = (name: string) => (unit ? `${name} (${unit})` : name);
  return (
    <section className="card" aria-labelledby="trials-title">
      <h2 id="trials-title">
        Trials ({sorted.length} / {total})
      </h2>
      {sorted.length === 0 ? (
        <p className="muted">No trial finished yet.</p>
      ) : (
        <div className="scroll-x">
          <table className="table" data-testid="trial-table">
            <thead>
              <tr>
                <th scope="col">Trial</th>
                <th scope="col">Kind</th>
                <th scope="col" className="num">{inUnit("RMS error")}</th>
                <th scope="col" className="num">Duration (s)</th>
                {joints.map((j) => (
                  <th scope="col" className="num" key={`j-${j}`}>
                    {inUnit(`${j} RMS`)}
                  </th>
                ))}
                {metrics.map((m) => (
                  <th
                    scope="col"
                    key={`m-${m}`}
                    className="num metric"
                    title={declared.get(m)?.meaning || m}
                  >
                    {header(m)}
                  </th>
                ))}
              </tr>
            </thead>
            <tbody>
              {sorted.map((t) => (
                <tr key={t.id} data-testid="trial-row">
                  <td>
                    <Link
                      to={`/sessions/${t.session_id}/trials/${t.index}`}
                      aria-label={`Trial ${t.index + 1} details`}
                    >
                      {t.index + 1}
                    </Link>
                  </td>
                  <td data-testid="trial-kind">{t.label}</td>
                  <td className="num" data-testid="trial-rms">
                    {fmtNum(t.rms_error, 4)}
                  </td>
                  <td className="num">{fmtNum(t.duration_s, 2)}</td>
                  {joints.map((j) => (
                    <td className="num" key={`j-${j}`}>
                      {fmtNum(t.joint_rms_error?.[j], 4)}
                    </td>
                  ))}
                  {metrics.map((m) => (
                    <td className="num metric" key={`m-${m}`}>
                      {fmtNum(t.metrics?.[m], 3)}
                    </td>
                  ))}
                </tr>
              ))}
            </tbody>
          </table>
        </div>
      )}
    </section>
  );
}
