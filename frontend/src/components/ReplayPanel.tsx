import { useState } from "react";
import { exportUrls, useReplayCheck } from "../api/exports";

/** Play a finished trial back in 3-D (viser recording, scrub bar at the bottom) or download it. */
export default function ReplayPanel({ sessionId, index }: { sessionId: number; index: number }) {
  const [open, setOpen] = useState(false);
  const check = useReplayCheck(sessionId, index, open);
  return (
    <section className="card" aria-labelledby="replay-title" data-testid="replay-panel">
      <h2 id="replay-title">Replay of trial {index + 1}</h2>
      {open && check.isPending && <p className="page-status">Building the replay…</p>}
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
            title={`Replay of trial ${index + 1} of session ${sessionId}`}
            data-testid="replay-frame"
          />
        </div>
      ) : (
        !open && (
          <button type="button" className="primary" onClick={() => setOpen(true)} data-testid="replay-play">
            Play in 3-D
          </button>
        )
      )}
      <p className="row">
        <a className="button" href={exportUrls.replayHtml(sessionId, index)} download data-testid="replay-download">
          Download replay (HTML, plays offline)
        </a>
        <a className="button" href={exportUrls.trialSamplesCsv(sessionId, index)} download data-testid="samples-csv">
          Samples (CSV)
        </a>
      </p>
    </section>
  );
}
