import { useTranslation } from "react-i18next";
import { Link, useParams } from "react-router-dom";
import {
  isActive,
  useDisplayToken,
  usePatient,
  useSession,
  useSessionEvents,
  useSiteZone,
  useTrials,
} from "../api/queries";
import ControlBar from "../components/ControlBar";
import EstopButton from "../components/EstopButton";
import EventList from "../components/EventList";
import LivePanel from "../components/LivePanel";
import SessionSummary from "../components/SessionSummary";
import { StatusBadge } from "../components/StatusBadge";
import TrialTable from "../components/TrialTable";
import ViewerFrame from "../components/ViewerFrame";
import { fmtDateTime, parseId } from "../format";

/** Statuses in which the session's robot or stimulation can move: E-STOP is shown. */
const CAN_MOVE = new Set(["starting", "running", "paused", "estopped"]);

function DisplayLink({ sessionId, timeZone }: { sessionId: number; timeZone?: string }) {
  const { t } = useTranslation();
  const token = useDisplayToken(sessionId);
  return (
    <div className="row">
      <button type="button" data-testid="display-token" onClick={() => token.mutate()}>
        {t("session.displayOpen")}
      </button>
      {token.data && (
        <a href={token.data.url} target="_blank" rel="noreferrer" data-testid="display-link">
          {t("session.displayLink", { time: fmtDateTime(token.data.expires_at, timeZone) })}
        </a>
      )}
      {token.isError && (
        <span role="alert" className="error">
          {token.error.message}
        </span>
      )}
    </div>
  );
}

function SessionBody({ id }: { id: number }) {
  const { t } = useTranslation();
  const session = useSession(id);
  const trials = useTrials(id);
  const events = useSessionEvents(id);
  const patient = usePatient(session.data?.patient_id ?? Number.NaN);
  const zone = useSiteZone(patient.data?.site_id);

  if (session.isPending) return <p className="page-status">{t("session.loading")}</p>;
  if (session.isError) {
    return (
      <p role="alert" className="error">
        {t("session.loadError", { id, message: session.error.message })}
      </p>
    );
  }
  const s = session.data;
  const active = isActive(s);
  const trialRows = trials.data?.data ?? [];
  const eventRows = events.data?.data ?? [];
  const pct = s.trials_total > 0 ? Math.round((100 * s.trials_done) / s.trials_total) : 0;

  return (
    <div className="stack">
      {active && CAN_MOVE.has(s.status) && <EstopButton sessionId={s.id} />}
      <p>
        <Link to={`/patients/${s.patient_id}`}>{t("session.backToPatient")}</Link>
      </p>
      <section className="session-head" aria-labelledby="session-title">
        <h1 id="session-title">
          {t("session.title", { id: s.id })} <span className="muted">{s.kind}</span>
        </h1>
        <div className="session-meta">
          <StatusBadge status={s.status} testId="session-status" />
          <span className="progress-text">
            {t("session.trials")}{" "}
            <span data-testid="session-progress">
              {s.trials_done} / {s.trials_total}
            </span>
          </span>
          <progress max={100} value={pct} aria-label={t("session.progress")}>
            {pct}%
          </progress>
          <span className="muted">{t("session.pacing", { pacing: t(`pacing.${s.pacing}`, { defaultValue: s.pacing }) })}</span>
          <span className="muted">{t("session.started", { time: fmtDateTime(s.started_at, zone) })}</span>
          {s.finished_at && (
            <span className="muted">{t("session.finished", { time: fmtDateTime(s.finished_at, zone) })}</span>
          )}
        </div>
        {s.detail && (
          <p className={s.status === "failed" ? "error" : "notice"} data-testid="session-detail">
            {s.detail}
          </p>
        )}
        {active && <ControlBar sessionId={s.id} status={s.status} />}
        {active && <DisplayLink sessionId={s.id} timeZone={zone} />}
      </section>
      {active ? (
        <LivePanel
          sessionId={s.id}
          active={active}
          unit={s.error_unit}
          trials={trialRows}
          trialsTotal={s.trials_total}
          viewer={<ViewerFrame session={s} />}
          kind={s.kind}
        />
      ) : (
        <SessionSummary session={s} trials={trialRows} events={eventRows} />
      )}
      <TrialTable trials={trialRows} total={s.trials_total} kind={s.kind} />
      <EventList events={eventRows} timeZone={zone} />
    </div>
  );
}

export default function SessionPage() {
  const { t } = useTranslation();
  const id = parseId(useParams().id);
  if (!Number.isFinite(id)) return <p className="error">{t("session.invalid")}</p>;
  return <SessionBody key={id} id={id} />;
}
