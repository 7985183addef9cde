// Unassisted tracking (no FES, no robot help) at the start and end of every session of a
// patient: its kind's standard tasks' RMS errors per block, and the start-of-session mean over
// the sessions (the measure of paper 003, Fig. 13).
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
}: {
  session: UnassistedSession;
  block: "start" | "end";
  columns: Task[];
}) {
  const tasks = session[block];
  const mean = block === "start" ? session.start_mean : session.end_mean;
  return (
    <tr data-testid={`unassisted-${session.session_id}-${block}`}>
      {block === "start" && (
        <>
          <th scope="rowgroup" rowSpan={2}>
            <Link to={`/sessions/${session.session_id}`}>#{session.session_id}</Link>
          </th>
          <td rowSpan={2}>{fmtDateTime(session.created_at)}</td>
        </>
      )}
      <td>{block}</td>
      {columns.map((c) => (
        <td key={taskKey(c)} className="num">
          {fmtNum(tasks.find((t) => taskKey(t) === taskKey(c))?.rms_error, 1)}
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
}: {
  patientId: number;
  sessionsActive: boolean;
}) {
  const query = usePatientUnassisted(patientId, sessionsActive);
  if (query.isError) {
    return (
      <p role="alert" className="error">
        Could not load the unassisted tracking errors: {query.error.message}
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
      <h2 id="unassisted-title">Unassisted tracking</h2>
      <table className="table compact">
        <caption>
          RMS tracking error ({unit}) of the standard tasks with no FES and no robot help, at the
          start and end of each session
        </caption>
        <thead>
          <tr>
            <th scope="col">Session</th>
            <th scope="col">Date</th>
            <th scope="col">Block</th>
            {columns.map((c) => (
              <th scope="col" key={taskKey(c)} className="num">
                {c.title}
              </th>
            ))}
            <th scope="col" className="num">
              Mean
            </th>
          </tr>
        </thead>
        {sessions.map((s) => (
          <tbody key={s.session_id}>
            <BlockRow session={s} block="start" columns={columns} />
            <BlockRow session={s} block="end" columns={columns} />
          </tbody>
        ))}
      </table>
      {trend.length > 1 && (
        <LineChart
          testId="patient-unassisted-trend"
          ariaLabel="Mean unassisted tracking error at the start of each session"
          xs={trend.map((_, k) => k + 1)}
          ys={trend.map((s) => s.start_mean ?? Number.NaN)}
          xLabel="session"
          yLabel={`start-of-session RMS (${unit})`}
          seriesLabel="start of session"
          color="#0b5cad"
          height={160}
          points
          integerX
        />
      )}
    </section>
  );
}
