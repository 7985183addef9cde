// A finished session at a glance: unassisted tracking at the start and end, the error
// and the stimulation over the trials, the safety events, and the way to each trial.
import { useTranslation } from "react-i18next";
import { Link } from "react-router-dom";
import type { EventRead, SessionRead, TrialRead } from "../api/client";
import { useProtocols } from "../api/queries";
import { fmtNum } from "../format";
import LineChart from "./LineChart";

const SAFETY = /estop|protective|safety|limit|trip|missed|interrupt|fail/;

export const isSafetyEvent = (e: EventRead): boolean => SAFETY.test(e.kind);

function mean(xs: number[]): number {
  return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : Number.NaN;
}

export default function SessionSummary({
  session,
  trials,
  events,
}: {
  session: SessionRead;
  trials: TrialRead[];
  events: EventRead[];
}) {
  const { t } = useTranslation();
  const info = useProtocols().data?.data.find((p) => p.kind === session.kind);
  const sorted = [...trials].sort((a, b) => a.index - b.index);
  const assisted = sorted.filter((x) => x.block === "assisted" || x.block === "");
  const unit = session.error_unit;
  const tasks = [...new Set(sorted.filter((x) => x.block === "start" || x.block === "end").map((x) => x.task))];
  const blockError = (block: string, task: string) =>
    mean(sorted.filter((x) => x.block === block && x.task === task).map((x) => x.rms_error));
  const pwMetrics = (info?.metrics ?? []).filter((m) => m.role === "mean_pulse_width").map((m) => m.name);
  const stim = assisted.map((x) => mean(pwMetrics.map((m) => x.metrics[m]).filter((v): v is number => Number.isFinite(v))));
  const safety = events.filter(isSafetyEvent);
  const xRange: [number, number] = [0.5, Math.max(1, assisted.length) + 0.5];
  const last = assisted[assisted.length - 1] ?? sorted[sorted.length - 1];
  return (
    <section className="card" aria-labelledby="summary-title" data-testid="session-summary">
      <h2 id="summary-title">{t("summary.title")}</h2>
      <dl className="facts">
        <div>
          <dt>{t("summary.trials")}</dt>
          <dd>
            {session.trials_done} / {session.trials_total}
          </dd>
        </div>
        <div>
          <dt>{t("summary.firstError", { unit })}</dt>
          <dd data-testid="summary-first-error">{fmtNum(assisted[0]?.rms_error, 3)}</dd>
        </div>
        <div>
          <dt>{t("summary.lastError", { unit })}</dt>
          <dd data-testid="summary-last-error">{fmtNum(assisted[assisted.length - 1]?.rms_error, 3)}</dd>
        </div>
        <div>
          <dt>{t("summary.safety")}</dt>
          <dd data-testid="summary-safety">{safety.length}</dd>
        </div>
      </dl>
      <h3>{t("summary.unassisted")}</h3>
      {tasks.length === 0 ? (
        <p className="muted">{t("summary.noUnassisted")}</p>
      ) : (
        <table className="table compact" data-testid="summary-unassisted">
          <thead>
            <tr>
              <th scope="col">{t("summary.task")}</th>
              <th scope="col" className="num">{t("summary.start", { unit })}</th>
              <th scope="col" className="num">{t("summary.end", { unit })}</th>
            </tr>
          </thead>
          <tbody>
            {tasks.map((task) => (
              <tr key={task}>
                <th scope="row">{task}</th>
                <td className="num">{fmtNum(blockError("start", task), 3)}</td>
                <td className="num">{fmtNum(blockError("end", task), 3)}</td>
              </tr>
            ))}
          </tbody>
        </table>
      )}
      <div className="chart-pair">
        <div>
          <h3>{t("summary.errorOverTrials")}</h3>
          <LineChart
            testId="summary-error-chart"
            ariaLabel={t("summary.errorOverTrials")}
            xs={assisted.map((_, k) => k + 1)}
            ys={assisted.map((x) => x.rms_error)}
            xLabel={t("chart.trialAxis")}
            yLabel={t("summary.errorAxis", { unit })}
            seriesLabel={t("summary.error")}
            color="#b3261e"
            height={220}
            points
            integerX
            xRange={xRange}
          />
        </div>
        {pwMetrics.length > 0 && (
          <div>
            <h3>{t("summary.stimOverTrials")}</h3>
            <LineChart
              testId="summary-stim-chart"
              ariaLabel={t("summary.stimOverTrials")}
              xs={assisted.map((_, k) => k + 1)}
              ys={stim}
              xLabel={t("chart.trialAxis")}
              yLabel={t("summary.stimAxis")}
              seriesLabel={t("summary.stim")}
              color="#0b5cad"
              height={220}
              points
              integerX
              xRange={xRange}
            />
          </div>
        )}
      </div>
      <h3>{t("summary.safetyTitle")}</h3>
      {safety.length === 0 ? (
        <p className="muted" data-testid="summary-no-safety">{t("summary.noSafety")}</p>
      ) : (
        <ul data-testid="summary-safety-list">
          {safety.map((e) => (
            <li key={e.id}>
              <strong>{e.kind}</strong> {e.detail}
            </li>
          ))}
        </ul>
      )}
      {last && (
        <p>
          <Link to={`/sessions/${session.id}/trials/${last.index}`} data-testid="summary-replay">
            {t("summary.replay", { n: last.index + 1 })}
          </Link>
        </p>
      )}
    </section>
  );
}
