import { Link } from "react-router-dom";
import type { SessionRead } from "../api/client";
import { fmtDateTime } from "../format";
import { StatusBadge } from "./StatusBadge";

export default function SessionsTable({
  sessions,
  timeZone,
}: {
  sessions: SessionRead[];
  timeZone?: string;
}) {
  if (sessions.length === 0) return <p className="muted">No sessions yet.</p>;
  return (
    <table className="table" data-testid="session-table">
      <thead>
        <tr>
          <th scope="col">Session</th>
          <th scope="col">Status</th>
          <th scope="col">Kind</th>
          <th scope="col">Pacing</th>
          <th scope="col">Trials</th>
          <th scope="col">Created</th>
        </tr>
      </thead>
      <tbody>
        {sessions.map((s) => (
          <tr key={s.id} data-testid="session-row">
            <td>
              <Link to={`/sessions/${s.id}`}>Session #{s.id}</Link>
            </td>
            <td>
              <StatusBadge status={s.status} />
            </td>
            <td>{s.kind}</td>
            <td>{s.pacing}</td>
            <td>
              {s.trials_done} / {s.trials_total}
            </td>
            <td>{fmtDateTime(s.created_at, timeZone)}</td>
          </tr>
        ))}
      </tbody>
    </table>
  );
}
