// Unassisted tracking (no FES, no robot help) at the start and end of every session of a
// patient: its kind's standard tasks' RMS errors per block, and the start-of-session mean over
// the sessions (the measure of paper 003, Fig. 13).
import { useTranslation } from "react-i18next";
import { Link } from "react-router-dom";
import type { UnassistedSession } from "../api/client";
import { usePatientUnassisted } from "../api/queries";
import { fmtDateTime, fmtNum } from "../format";
import LineChart from "./LineChart";

type Task = UnassistedSession["start"][number];

const taskKey = (t: Task) => t.task;

function taskColumns(sessions: UnassistedSession[]): Task[] {
  const seen = new Map<string, Task>();
  // in the order the sessions ran them (each kind declares its tasks in order)
  for (const s of sessions) for (const t of [...s.start, ...s.end]) if (!seen.has(taskKey(t))) seen.set(taskKey(t), t);
  return [...seen.values()];
}

function BlockRow({
  session,
  block,
  columns,
  timeZone,
}: {
  session: UnassistedSession;
  block: "start" | "end";
  columns: Task[];
  timeZone?: string;
}) {
  const { t } = useTranslation();
  const tasks = session[block];
  const mean = block === "start" ? session.start_mean : session.end_mean;
  return (
    <tr data-testid={`unassisted-${session.session_id}-${block}`}>
      {block === "start" && (
        <>
          <th scope="rowgroup" rowSpan={2}>
            <Link to={`/sessions/${session.session_id}`}>#{session.session_id}</Link>
          </th>
          <td rowSpan={2}>{fmtDateTime(session.created_at, timeZone)}</td>
        </>
      )}
      <td>{t(`unassisted.${block}`)}</td>
      {columns.map((c) => (
        <td key={taskKey(c)} className="num">
          {fmtNum(tasks.find((x) => taskKey(x) === taskKey(c))?.rms_error, 1)}
        </td>
      ))}
      <td className="num" data-testid={`unassisted-${session.session_id}-${block}-mean`}>
        {fmtNum(mean, 1)}
      </td>
    </tr>
  );
}

/** The patient's unassisted tracking errors per session; nothing when there are none. */
export default function UnassistedTrackingPanel({
  patientId,
  sessionsActive,
  timeZone,
}: {
  patientId: number;
  sessionsActive: boolean;
  timeZone?: string;
}) {
  const { t } = useTranslation();
  const query = usePatientUnassisted(patientId, sessionsActive);
  if (query.isError) {
    return (
      <p role="alert" className="error">
        {t("unassisted.loadError", { message: query.error.message })}
      </p>
    );
  }
  const sessions = query.data?.data ?? [];
  if (sessions.length === 0) return null;
  const columns = taskColumns(sessions);
  const unit = sessions[0]?.error_unit ?? "";
  const trend = sessions.filter((s) => s.start_mean !== null);
  return (
    <section className="card" aria-labelledby="unassisted-title" data-testid="patient-unassisted">
      <h2 id="unassisted-title">{t("unassisted.title")}</h2>
      <table className="table compact">
        <caption>{t("unassisted.caption", { unit })}</caption>
        <thead>
          <tr>
            <th scope="col">{t("unassisted.session")}</th>
            <th scope="col">{t("unassisted.date")}</th>
            <th scope="col">{t("unassisted.block")}</th>
            {columns.map((c) => (
              <th scope="col" key={taskKey(c)} className="num">
                {c.title}
              </th>
            ))}
            <th scope="col" className="num">
              {t("unassisted.mean")}
            </th>
          </tr>
        </thead>
        {sessions.map((s) => (
          <tbody key={s.session_id}>
            <BlockRow session={s} block="start" columns={columns} timeZone={timeZone} />
            <BlockRow session={s} block="end" columns={columns} timeZone={timeZone} />
          </tbody>
        ))}
      </table>
      {trend.length > 1 && (
        <LineChart
          testId="patient-unassisted-trend"
          ariaLabel={t("unassisted.trendLabel")}
          xs={trend.map((_, k) => k + 1)}
          ys={trend.map((s) => s.start_mean ?? Number.NaN)}
          xLabel={t("unassisted.session")}
          yLabel={t("unassisted.trendAxis", { unit })}
          seriesLabel={t("unassisted.startOfSession")}
          color="#0b5cad"
          height={160}
          points
          integerX
        />
      )}
    </section>
  );
}
