import { useTranslation } from "react-i18next";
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
  const { t } = useTranslation();
  if (sessions.length === 0) return <p className="muted">{t("sessions.none")}</p>;
  return (
    <table className="table" data-testid="session-table">
      <thead>
        <tr>
          <th scope="col">{t("sessions.session")}</th>
          <th scope="col">{t("sessions.status")}</th>
          <th scope="col">{t("sessions.kind")}</th>
          <th scope="col">{t("sessions.pacing")}</th>
          <th scope="col">{t("sessions.trials")}</th>
          <th scope="col">{t("sessions.created")}</th>
        </tr>
      </thead>
      <tbody>
        {sessions.map((s) => (
          <tr key={s.id} data-testid="session-row">
            <td>
              <Link to={`/sessions/${s.id}`}>{t("sessions.link", { id: s.id })}</Link>
            </td>
            <td>
              <StatusBadge status={s.status} />
            </td>
            <td>{s.kind}</td>
            <td>{t(`pacing.${s.pacing}`, { defaultValue: s.pacing })}</td>
            <td>
              {s.trials_done} / {s.trials_total}
              {s.trials_total > 0 && ` (${Math.round((100 * s.trials_done) / s.trials_total)} %)`}
            </td>
            <td>{fmtDateTime(s.created_at, timeZone)}</td>
          </tr>
        ))}
      </tbody>
    </table>
  );
}
