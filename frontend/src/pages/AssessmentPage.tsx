import { useState } from "react";
import { Link, useParams } from "react-router-dom";
import { useAssessment, useCorrectAssessment, useInstruments, useVersions } from "../api/clinical";
import { useMe } from "../api/queries";
import AssessmentForm from "../components/clinical/AssessmentForm";
import { fmtDateTime, parseId } from "../format";

/** One assessment: the current version, its version history, and the correction form. */
export default function AssessmentPage() {
  const id = parseId(useParams().id);
  const row = useAssessment(id);
  const versions = useVersions(id);
  const instruments = useInstruments();
  const correct = useCorrectAssessment(id);
  const me = useMe();
  const [editing, setEditing] = useState(false);
  if (row.isPending) return <p className="page-status">Loading assessment…</p>;
  if (row.isError) return <p role="alert" className="error">Could not load assessment: {row.error.message}</p>;
  const a = row.data;
  const info = instruments.data?.data.find((c) => c.instrument === a.instrument);
  const canWrite = me.data?.role === "admin" || me.data?.role === "therapist";
  return (
    <div className="stack">
      <p><Link to={`/patients/${a.patient_id}`}>← Patient</Link></p>
      <section className="card">
        <h1 data-testid="assessment-heading">
          {a.instrument === "fmaue" ? "FMA-UE" : "ARAT"} of {a.assessed_on} ({a.phase}, {a.arm} arm)
        </h1>
        <p>
          Total <strong data-testid="assessment-current-total">{a.total}</strong> / {a.max_total}; version {a.version};
          assessor {a.assessor}
        </p>
        <dl className="facts">
          {Object.entries(a.subtotals).map(([g, v]) => (
            <div key={g}><dt>{info?.groups[g] ?? g}</dt><dd>{v}</dd></div>
          ))}
        </dl>
        {a.notes && <p className="notes">{a.notes}</p>}
        {canWrite && !editing && (
          <button type="button" onClick={() => setEditing(true)} data-testid="assessment-correct">Correct…</button>
        )}
      </section>
      {editing && info && (
        <section className="card">
          <h2>Correction (makes version {a.version + 1})</h2>
          <AssessmentForm
            info={info}
            initial={a}
            defaultArm={a.arm}
            correction
            pending={correct.isPending}
            error={correct.error}
            onSubmit={(v) =>
              correct.mutate(
                { assessed_on: v.assessed_on, assessor: v.assessor, phase: v.phase, arm: v.arm, items: v.items, notes: v.notes, reason: v.reason ?? "" },
                { onSuccess: () => setEditing(false) },
              )
            }
          />
        </section>
      )}
      <section className="card" aria-labelledby="versions-title">
        <h2 id="versions-title">Version history</h2>
        <ol data-testid="assessment-versions">
          {(versions.data?.data ?? []).map((v) => (
            <li key={v.version}>
              <strong>Version {v.version}</strong>, total {v.total}, {fmtDateTime(v.changed_at)} by {v.changed_by_email ?? "?"}
              {v.reason && <> — reason: <q>{v.reason}</q></>}
              {v.changes.length > 0 && (
                <ul>
                  {v.changes.map((c) => (
                    <li key={c.field}>{c.field}: {JSON.stringify(c.old)} → {JSON.stringify(c.new)}</li>
                  ))}
                </ul>
              )}
            </li>
          ))}
        </ol>
      </section>
    </div>
  );
}
