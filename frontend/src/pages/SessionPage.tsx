import { Link, useParams } from "react-router-dom";
import { isActive, useSession, useSessionEvents, useTrials } from "../api/queries";
import ControlBar from "../components/ControlBar";
import EstopButton from "../components/EstopButton";
import EventList from "../components/EventList";
import LivePanel from "../components/LivePanel";
import { StatusBadge } from "../components/StatusBadge";
import TrialTable from "../components/TrialTable";
import ViewerFrame from "../components/ViewerFrame";
import { fmtDateTime, parseId } from "../format";

function SessionBody({ id }: { id: number }) {
  const session = useSession(id);
  const trials = useTrials(id);
  const events = useSessionEvents(id);

  if (session.isPending) return <p className="page-status">Loading session…</p>;
  if (session.isError) {
    return (
      <p role="alert" className="error">
        Could not load session {id}: {session.error.message}
      </p>
    );
  }
  const s = session.data;
  const active = isActive(s);
  const trialRows = trials.data?.data ?? [];
  const pct = s.trials_total > 0 ? Math.round((100 * s.trials_done) / s.trials_total) : 0;

  return (
    <div className="stack">
      <p>
        <Link to={`/patients/${s.patient_id}`}>← Patient</Link>
      </p>
      <section className="session-head" aria-labelledby="session-title">
        <h1 id="session-title">
          Session #{s.id} <span className="muted">{s.kind}</span>
        </h1>
        <div className="session-meta">
          <StatusBadge status={s.status} testId="session-status" />
          <span className="progress-text">
            Trials <span data-testid="session-progress">{s.trials_done} / {s.trials_total}</span>
          </span>
          <progress max={100} value={pct} aria-label="Session progress">
            {pct}%
          </progress>
          <span className="muted">pacing: {s.pacing}</span>
          <span className="muted">started: {fmtDateTime(s.started_at)}</span>
          {s.finished_at && <span className="muted">finished: {fmtDateTime(s.finished_at)}</span>}
        </div>
        {s.detail && (
          <p className={s.status === "failed" ? "error" : "notice"} data-testid="session-detail">
            {s.detail}
          </p>
        )}
        <ControlBar sessionId={s.id} status={s.status} />
      </section>
      <LivePanel
        sessionId={s.id}
        active={active}
        unit={s.error_unit}
        trials={trialRows}
        trialsTotal={s.trials_total}
        viewer={<ViewerFrame session={s} />}
        kind={s.kind}
      />
      <TrialTable trials={trialRows} total={s.trials_total} kind={s.kind} />
      <EventList events={events.data?.data ?? []} />
    </div>
  );
}

export default function SessionPage() {
  const id = parseId(useParams().id);
  if (!Number.isFinite(id)) return <p className="error">Invalid session id.</p>;
  return (
    <>
      {/* Rendered first (before the page content) so it is first in tab order. */}
      <EstopButton sessionId={id} />
      <SessionBody key={id} id={id} />
    </>
  );
}
