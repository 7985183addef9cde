// How the patient is doing over sessions, at a glance: unassisted tracking error, mean
// stimulation, FMA-UE and ARAT (with the MCID marked), and the adherence to the plan.
import { useTranslation } from "react-i18next";
import { useAssessments, useInstruments } from "../api/clinical";
import type { SessionRead } from "../api/client";
import { usePatientUnassisted, useProtocols, useSessionsTrials } from "../api/queries";
import { fmtNum, instrumentName } from "../format";
import TotalsChart from "./clinical/TotalsChart";
import LineChart from "./LineChart";

const OVER = new Set(["completed", "stopped", "failed", "interrupted"]);

function mean(xs: number[]): number {
  return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : Number.NaN;
}

export default function ProgressPanel({
  patientId,
  sessions,
}: {
  patientId: number;
  sessions: SessionRead[];
}) {
  const { t } = useTranslation();
  const ordered = [...sessions].sort((a, b) => a.id - b.id);
  const unassisted = usePatientUnassisted(patientId, false).data?.data ?? [];
  const protocols = useProtocols().data?.data ?? [];
  const recent = ordered.slice(-30);
  const trials = useSessionsTrials(recent.map((s) => s.id));
  const instruments = useInstruments().data?.data ?? [];
  const assessments = useAssessments(patientId).data?.data ?? [];

  // unassisted error: the end block of each session that had one (start when no end)
  const withUnassisted = [...unassisted]
    .filter((u) => u.end_mean != null || u.start_mean != null)
    .sort((a, b) => a.session_id - b.session_id);
  const unit = withUnassisted[0]?.error_unit ?? "";
  // mean stimulation over each session's assisted trials (declared mean-pulse-width metrics)
  const stimulation = recent.map((s, k) => {
    const rows = trials[k]?.data?.data ?? [];
    const names = (protocols.find((p) => p.kind === s.kind)?.metrics ?? [])
      .filter((m) => m.role === "mean_pulse_width")
      .map((m) => m.name);
    const per = rows
      .filter((r) => r.block === "assisted")
      .map((r) => mean(names.map((n) => r.metrics[n]).filter((v): v is number => Number.isFinite(v))))
      .filter((v) => Number.isFinite(v));
    return mean(per);
  });
  const stimXs = recent.map((_, k) => k + 1).filter((_, k) => Number.isFinite(stimulation[k]));
  const stimYs = stimulation.filter((v) => Number.isFinite(v));

  const over = ordered.filter((s) => OVER.has(s.status));
  const completed = over.filter((s) => s.status === "completed").length;
  const planned = over.reduce((n, s) => n + s.trials_total, 0);
  const done = over.reduce((n, s) => n + s.trials_done, 0);

  return (
    <section className="card" aria-labelledby="progress-title" data-testid="progress-panel">
      <h2 id="progress-title">{t("progress.title")}</h2>
      <p data-testid="adherence">
        {over.length === 0
          ? t("progress.noSessions")
          : t("progress.adherence", {
              completed,
              sessions: over.length,
              pct: fmtNum((100 * completed) / over.length, 0),
              done,
              planned,
              trialsPct: fmtNum(planned ? (100 * done) / planned : Number.NaN, 0),
            })}
      </p>
      <div className="progress-grid">
        <div>
          <h3>{t("progress.unassisted")}</h3>
          {withUnassisted.length === 0 ? (
            <p className="hint">{t("progress.noUnassisted")}</p>
          ) : (
            <LineChart
              testId="progress-unassisted"
              ariaLabel={t("progress.unassisted")}
              xs={withUnassisted.map((_, k) => k + 1)}
              ys={withUnassisted.map((u) => u.start_mean ?? Number.NaN)}
              extra={[
                {
                  label: t("progress.end"),
                  ys: withUnassisted.map((u) => u.end_mean ?? Number.NaN),
                  color: "#b3261e",
                },
              ]}
              xLabel={t("progress.sessionAxis")}
              yLabel={t("progress.errorAxis", { unit })}
              seriesLabel={t("progress.start")}
              color="#52606d"
              height={200}
              points
              integerX
              xRange={[0.5, withUnassisted.length + 0.5]}
            />
          )}
        </div>
        <div>
          <h3>{t("progress.stimulation")}</h3>
          {stimYs.length === 0 ? (
            <p className="hint">{t("progress.noStimulation")}</p>
          ) : (
            <LineChart
              testId="progress-stimulation"
              ariaLabel={t("progress.stimulation")}
              xs={stimXs}
              ys={stimYs}
              xLabel={t("progress.sessionAxis")}
              yLabel={t("summary.stimAxis")}
              seriesLabel={t("summary.stim")}
              color="#0b5cad"
              height={200}
              points
              integerX
              xRange={[0.5, recent.length + 0.5]}
            />
          )}
        </div>
        {instruments.map((c) => {
          const rows = assessments.filter((r) => r.instrument === c.instrument);
          return (
            <div key={c.instrument}>
              <h3>{t("progress.instrument", { name: c.title })}</h3>
              {rows.length === 0 ? (
                <p className="hint">{t("progress.noInstrument", { name: instrumentName(c.instrument) })}</p>
              ) : (
                <TotalsChart info={c} rows={rows} />
              )}
            </div>
          );
        })}
      </div>
    </section>
  );
}
