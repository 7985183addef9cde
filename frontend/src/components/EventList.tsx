import { useTranslation } from "react-i18next";
import type { EventRead } from "../api/client";
import { fmtTime } from "../format";

export default function EventList({ events, timeZone }: { events: EventRead[]; timeZone?: string }) {
  const { t } = useTranslation();
  const newestFirst = [...events].sort((a, b) => (a.at < b.at ? 1 : a.at > b.at ? -1 : b.id - a.id));
  return (
    <section className="card" aria-labelledby="events-title">
      <h2 id="events-title">{t("events.title")}</h2>
      {newestFirst.length === 0 ? (
        <p className="muted">{t("events.none")}</p>
      ) : (
        <ol className="events" data-testid="event-list" tabIndex={0} aria-labelledby="events-title">
          {newestFirst.map((e) => (
            <li key={e.id} data-testid="event-row">
              <time dateTime={e.at}>{fmtTime(e.at, timeZone)}</time>
              <span className={`event-kind event-${e.kind}`}>{e.kind}</span>
              <span>{e.detail}</span>
            </li>
          ))}
        </ol>
      )}
    </section>
  );
}
