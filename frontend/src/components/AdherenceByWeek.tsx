// Adherence week by week: the sessions a patient finished against those created for them,
// each week (Monday to Sunday) counted in the site's time zone.
import { useTranslation } from "react-i18next";
import type { SessionRead } from "../api/client";
import { weekOf, zoneName } from "../format";

export default function AdherenceByWeek({
  sessions,
  timeZone,
}: {
  sessions: SessionRead[];
  timeZone?: string;
}) {
  const { t } = useTranslation();
  if (sessions.length === 0) return null;
  const weeks = new Map<string, { created: number; completed: number; done: number; total: number }>();
  for (const s of sessions) {
    const week = weekOf(s.created_at, timeZone);
    const w = weeks.get(week) ?? { created: 0, completed: 0, done: 0, total: 0 };
    w.created += 1;
    if (s.status === "completed") w.completed += 1;
    w.done += s.trials_done;
    w.total += s.trials_total;
    weeks.set(week, w);
  }
  const rows = [...weeks.entries()].sort(([a], [b]) => (a < b ? 1 : -1));
  return (
    <table className="table compact adherence" data-testid="adherence-weeks">
      <caption>{t("adherence.caption", { zone: zoneName(timeZone) })}</caption>
      <thead>
        <tr>
          <th scope="col">{t("adherence.week")}</th>
          <th scope="col">{t("adherence.sessions")}</th>
          <th scope="col">{t("adherence.trials")}</th>
        </tr>
      </thead>
      <tbody>
        {rows.map(([week, w]) => (
          <tr key={week} data-testid="adherence-week">
            <td>{t("adherence.weekOf", { day: week })}</td>
            <td>
              {t("adherence.sessionsDone", {
                completed: w.completed,
                created: w.created,
                pct: Math.round((100 * w.completed) / w.created),
              })}
            </td>
            <td>
              {w.total > 0
                ? t("adherence.trialsDone", { done: w.done, total: w.total, pct: Math.round((100 * w.done) / w.total) })
                : "—"}
            </td>
          </tr>
        ))}
      </tbody>
    </table>
  );
}
