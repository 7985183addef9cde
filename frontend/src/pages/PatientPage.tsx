import { useTranslation } from "react-i18next";
import { Link, useParams } from "react-router-dom";
import { isActive, useMe, usePatient, usePatientSessions, useSiteZone } from "../api/queries";
import ExportsPanel from "../components/ExportsPanel";
import ProgressPanel from "../components/ProgressPanel";
import SessionsTable from "../components/SessionsTable";
import ClinicalPanel from "../components/clinical/ClinicalPanel";
import StartSessionForm from "../components/StartSessionForm";
import UnassistedTrackingPanel from "../components/UnassistedTrackingPanel";
import { fmtDateTime, parseId } from "../format";

export default function PatientPage() {
  const id = parseId(useParams().id);
  const patient = usePatient(id);
  const sessions = usePatientSessions(id);
  const role = useMe().data?.role;
  const canWrite = role === "admin" || role === "therapist";
  const { t } = useTranslation();
  const zone = useSiteZone(patient.data?.site_id);

  if (!Number.isFinite(id)) return <p className="error">Invalid patient id.</p>;
  if (patient.isPending) return <p className="page-status">Loading patient…</p>;
  if (patient.isError) {
    return (
      <section>
        <p role="alert" className="error">
          Could not load patient: {patient.error.message}
        </p>
        <Link to="/patients">Back to the patient list</Link>
      </section>
    );
  }
  const p = patient.data;
  return (
    <div className="stack">
      <p>
        <Link to="/patients">← Patients</Link>
      </p>
      <section className="card" aria-labelledby="patient-title">
        <h1 id="patient-title" data-testid="patient-code-heading">
          Patient {p.code}
        </h1>
        <dl className="facts" data-testid="patient-demographics">
          <div>
            <dt>Affected side</dt>
            <dd>{p.affected_side}</dd>
          </div>
          <div>
            <dt>Birth year</dt>
            <dd>{p.birth_year ?? "—"}</dd>
          </div>
          <div>
            <dt>Stroke date</dt>
            <dd>{p.stroke_date ?? "—"}</dd>
          </div>
          <div>
            <dt>Upper arm</dt>
            <dd>
              {p.upper_arm_length_m.toFixed(3)} m{p.upper_arm_estimated ? " (estimated)" : ""}
            </dd>
          </div>
          <div>
            <dt>Forearm</dt>
            <dd>
              {p.forearm_length_m.toFixed(3)} m{p.forearm_estimated ? " (estimated)" : ""}
            </dd>
          </div>
          <div>
            <dt>Hand</dt>
            <dd>{p.hand_length_m.toFixed(3)} m{p.hand_estimated ? " (estimated)" : ""}</dd>
          </div>
          <div>
            <dt>Sex</dt>
            <dd>{p.sex ?? "—"}</dd>
          </div>
          <div>
            <dt>Dominant side</dt>
            <dd>{p.dominant_side ?? "—"}</dd>
          </div>
          <div>
            <dt>Stroke type</dt>
            <dd>{p.stroke_type ?? "—"}</dd>
          </div>
          <div>
            <dt>Height / mass</dt>
            <dd>
              {p.height_m ? `${p.height_m} m` : "—"} / {p.mass_kg ? `${p.mass_kg} kg` : "—"}
            </dd>
          </div>
          <div>
            <dt>Max pulse width</dt>
            <dd data-testid="patient-max-pw">{p.max_pulse_width_us} µs</dd>
          </div>
          <div>
            <dt>Registered</dt>
            <dd>{fmtDateTime(p.created_at, zone)}</dd>
          </div>
        </dl>
        {p.notes ? (
          <p className="notes" data-testid="patient-notes">
            {p.notes}
          </p>
        ) : null}
        {p.archived_at ? <p className="hint">Archived {fmtDateTime(p.archived_at, zone)}</p> : null}
      </section>
      <nav aria-label={t("patient.sections")} className="section-nav card">
        <a href="#section-progress">{t("patient.progress")}</a>
        <a href="#section-sessions">{t("patient.sessions")}</a>
        {canWrite && !p.archived_at && <a href="#section-start">{t("patient.start")}</a>}
        <a href="#section-assessments">{t("patient.assessments")}</a>
        <a href="#section-exports">{t("patient.exports")}</a>
      </nav>
      <div id="section-progress">
        <ProgressPanel patientId={p.id} sessions={sessions.data?.data ?? []} />
      </div>
      <div id="section-sessions" className="stack">
        <section className="card" aria-labelledby="sessions-title">
          <h2 id="sessions-title">{t("patient.sessionsTitle")}</h2>
          {sessions.isError && (
            <p role="alert" className="error">
              {t("patient.sessionsError", { message: sessions.error.message })}
            </p>
          )}
          {sessions.data && <SessionsTable sessions={sessions.data.data} timeZone={zone} />}
        </section>
        <UnassistedTrackingPanel
          patientId={p.id}
          sessionsActive={sessions.data?.data.some((s) => isActive(s)) ?? false}
        />
      </div>
      {canWrite && !p.archived_at && (
        <div id="section-start">
          <StartSessionForm patientId={p.id} />
        </div>
      )}
      <div id="section-assessments">
        <ClinicalPanel patient={p} />
      </div>
      <div id="section-exports">
        <ExportsPanel patientId={p.id} />
      </div>
    </div>
  );
}
