import { useState } from "react";
import { useTranslation } from "react-i18next";
import { exportUrls, useReplayCheck } from "../api/exports";

/** Play a finished trial back in 3-D (viser recording, scrub bar at the bottom) or download it. */
export default function ReplayPanel({ sessionId, index }: { sessionId: number; index: number }) {
  const { t } = useTranslation();
  const [open, setOpen] = useState(false);
  const check = useReplayCheck(sessionId, index, open);
  return (
    <section className="card" aria-labelledby="replay-title" data-testid="replay-panel">
      <h2 id="replay-title">{t("replay.title", { n: index + 1 })}</h2>
      {open && check.isPending && <p className="page-status">{t("replay.building")}</p>}
      {open && check.isError && (
        <p role="alert" className="error">
          {check.error.message}
        </p>
      )}
      {open && check.isSuccess ? (
        <div className="viewer">
          <iframe
            key={`${sessionId}-${index}`}
            src={exportUrls.replayPlayer(sessionId, index)}
            title={t("replay.frame", { n: index + 1, id: sessionId })}
            data-testid="replay-frame"
          />
        </div>
      ) : (
        !open && (
          <button type="button" className="primary" onClick={() => setOpen(true)} data-testid="replay-play">
            {t("replay.play")}
          </button>
        )
      )}
      <p className="row">
        <a className="button" href={exportUrls.replayHtml(sessionId, index)} download data-testid="replay-download">
          {t("replay.download")}
        </a>
        <a className="button" href={exportUrls.trialSamplesCsv(sessionId, index)} download data-testid="samples-csv">
          {t("replay.csv")}
        </a>
      </p>
    </section>
  );
}
