// The patient's own screen: full screen, no login (a display token in the URL), no
// controls. The task view (the session's 3-D view), the score, and a large countdown
// while resting between trials.
import { useEffect, useRef, useState } from "react";
import { useTranslation } from "react-i18next";
import { useParams, useSearchParams } from "react-router-dom";
import { useDisplay } from "../api/queries";
import { useCollapsedViserPanel } from "../components/viserPanel";
import { fmtNum, parseId } from "../format";

function useNow(ms: number): number {
  const [now, setNow] = useState(() => Date.now());
  useEffect(() => {
    const id = window.setInterval(() => setNow(Date.now()), ms);
    return () => window.clearInterval(id);
  }, [ms]);
  return now;
}

export default function DisplayPage() {
  const { t } = useTranslation();
  const id = parseId(useParams().id);
  const [params] = useSearchParams();
  const token = params.get("token") ?? "";
  const state = useDisplay(id, token);
  const now = useNow(250);
  const frame = useRef<HTMLIFrameElement>(null);
  useCollapsedViserPanel(frame, state.data?.view_url ?? "");

  if (!token || state.isError) {
    return (
      <main className="display display-message" data-testid="display-error">
        <h1>{t("display.title")}</h1>
        <p role="alert">{t("display.invalid")}</p>
      </main>
    );
  }
  if (!state.data) {
    return (
      <main className="display display-message">
        <h1>{t("display.title")}</h1>
        <p>{t("display.loading")}</p>
      </main>
    );
  }
  const d = state.data;
  const next = d.next_trial_at ? new Date(d.next_trial_at).getTime() : Number.NaN;
  const left = Number.isFinite(next) ? Math.ceil((next - now) / 1000) : Number.NaN;
  const resting = Number.isFinite(left) && left > 0;
  return (
    <main className="display" data-testid="display-page">
      <h1 className="sr-only">{t("display.title")}</h1>
      <div className="display-view">
        {d.view_url ? (
          <iframe ref={frame} key={d.view_url} src={d.view_url} title={t("display.viewTitle")} data-testid="display-frame" />
        ) : (
          <p className="display-idle" data-testid="display-idle">
            {d.status === "queued" || d.status === "starting"
              ? t("display.waiting")
              : d.status === "completed"
                ? t("display.done")
                : t("display.status", { status: d.status })}
          </p>
        )}
        {resting && (
          <div className="display-countdown" role="timer" aria-live="polite" data-testid="display-countdown">
            <span>{t("display.nextIn")}</span>
            <strong>{left}</strong>
          </div>
        )}
      </div>
      <aside className="display-side" aria-label={t("display.scoreLabel")}>
        <p className="display-trial" data-testid="display-trial">
          {t("display.trial", { done: d.trials_done, total: d.trials_total })}
        </p>
        {d.score_percent != null && (
          <p className="display-score">
            <span>{t("display.score")}</span>
            <strong data-testid="display-score">{`${fmtNum(d.score_percent, 0)} %`}</strong>
          </p>
        )}
        {d.last_error != null && (
          <p className="display-error">
            {t("display.lastError")} {fmtNum(d.last_error, 3)} {d.error_unit}
          </p>
        )}
      </aside>
    </main>
  );
}
