import { Link, useParams } from "react-router-dom";
import { isActive, useMe, usePatient, usePatientSessions } from "../api/queries";
import ExportsPanel from "../components/ExportsPanel";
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
            <dd>{fmtDateTime(p.created_at)}</dd>
          </div>
        </dl>
        {p.notes ? (
          <p className="notes" data-testid="patient-notes">
            {p.notes}
          </p>
        ) : null}
        {p.archived_at ? <p className="hint">Archived {fmtDateTime(p.archived_at)}</p> : null}
      </section>
      <ClinicalPanel patient={p} />
      <ExportsPanel patientId={p.id} />
      <section className="card" aria-labelledby="sessions-title">
        <h2 id="sessions-title">Sessions</h2>
        {sessions.isError && (
          <p role="alert" className="error">
            Could not load sessions: {sessions.error.message}
          </p>
        )}
        {sessions.data && <SessionsTable sessions={sessions.data.data} />}
      </section>
      <UnassistedTrackingPanel
        patientId={p.id}
        sessionsActive={sessions.data?.data.some((s) => isActive(s)) ?? false}
      />
      {canWrite && !p.archived_at && <StartSessionForm patientId={p.id} />}
    </div>
  );
}
