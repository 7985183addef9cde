import { useState } from "react";
import { useTranslation } from "react-i18next";
import { Link, useParams } from "react-router-dom";
import { useAssessment, useCorrectAssessment, useInstruments, useVersions } from "../api/clinical";
import { useMe, usePatient, useSiteZone } from "../api/queries";
import AssessmentForm from "../components/clinical/AssessmentForm";
import { fmtDateTime, instrumentName, parseId } from "../format";

/** One assessment: the current version, its version history, and the correction form. */
export default function AssessmentPage() {
  const id = parseId(useParams().id);
  const row = useAssessment(id);
  const versions = useVersions(id);
  const instruments = useInstruments();
  const correct = useCorrectAssessment(id);
  const me = useMe();
  const [editing, setEditing] = useState(false);
  const { t } = useTranslation();
  const patient = usePatient(row.data?.patient_id ?? Number.NaN);
  const zone = useSiteZone(patient.data?.site_id);
  if (row.isPending) return <p className="page-status">{t("assessment.loading")}</p>;
  if (row.isError) return <p role="alert" className="error">{t("assessment.loadError", { message: row.error.message })}</p>;
  const a = row.data;
  const info = instruments.data?.data.find((c) => c.instrument === a.instrument);
  const canWrite = me.data?.role === "admin" || me.data?.role === "therapist";
  return (
    <div className="stack">
      <p><Link to={`/patients/${a.patient_id}?tab=assessments`}>{t("session.backToPatient")}</Link></p>
      <section className="card">
        <h1 data-testid="assessment-heading">
          {t("assessment.heading", {
            name: instrumentName(a.instrument),
            date: a.assessed_on,
            phase: t(`assessments.phases.${a.phase}`),
            arm: t(`common.side.${a.arm}`),
          })}
        </h1>
        <p>
          {t("assessments.total")} <strong data-testid="assessment-current-total">{a.total}</strong>{" "}
          {t("assessment.summary", { max: a.max_total, version: a.version, assessor: a.assessor })}
        </p>
        <dl className="facts">
          {Object.entries(a.subtotals).map(([g, v]) => (
            <div key={g}><dt>{info?.groups[g] ?? g}</dt><dd>{v}</dd></div>
          ))}
        </dl>
        {a.notes && <p className="notes">{a.notes}</p>}
        {canWrite && !editing && (
          <button type="button" onClick={() => setEditing(true)} data-testid="assessment-correct">{t("assessment.correct")}</button>
        )}
      </section>
      {editing && info && (
        <section className="card">
          <h2>{t("assessment.correction", { version: a.version + 1 })}</h2>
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
        <h2 id="versions-title">{t("assessment.history")}</h2>
        <ol data-testid="assessment-versions">
          {(versions.data?.data ?? []).map((v) => (
            <li key={v.version}>
              <strong>{t("assessment.version", { version: v.version })}</strong>
              {t("assessment.versionLine", {
                total: v.total,
                time: fmtDateTime(v.changed_at, zone),
                who: v.changed_by_email ?? "?",
              })}
              {v.reason && <> {t("assessment.reasonLabel")} <q>{v.reason}</q></>}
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
