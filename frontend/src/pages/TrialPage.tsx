// One stored trial: its metrics and plots of its sample columns, plus the
// station's own plots (stations/index.ts) when it has any.
import i18n from "../i18n";
import { useTranslation } from "react-i18next";
import { Link, useParams } from "react-router-dom";
import {
  useProtocols,
  useSession,
  useTrialSamples,
  useTrials,
  type TrialSamples,
} from "../api/queries";
import LineChart from "../components/LineChart";
import ReplayPanel from "../components/ReplayPanel";
import { fmtNum, parseId } from "../format";
import { stationViews } from "../stations";

const COLOURS = ["#0b5cad", "#b3261e", "#2f855a", "#6b46c1", "#c05621", "#2c7a7b"];

/** Reference and actual column pairs of a trial's samples, by the columns' names. */
export function referencePairs(samples: TrialSamples): [string, string][] {
  const names = Object.keys(samples.columns);
  const has = new Set(names);
  const pairs: [string, string][] = [];
  for (const ref of names) {
    const m = /^(q_)?ref_(.+)$/.exec(ref) ?? /^(.+)_ref$/.exec(ref) ?? /^path_(.+)$/.exec(ref);
    if (!m) continue;
    const rest = m[2] ?? m[1] ?? "";
    const candidates = ref.startsWith("q_ref_")
      ? [`q_${rest}`]
      : ref.endsWith("_ref")
        ? [ref.slice(0, -4)]
        : [`hand_${rest}`, rest];
    const actual = candidates.find((c) => has.has(c));
    if (!actual) continue;
    const ys = samples.columns[ref] ?? [];
    const lo = Math.min(...ys);
    const hi = Math.max(...ys);
    if (!(hi - lo > 1e-9)) continue; // a still reference says nothing
    pairs.push([ref, actual]);
  }
  return pairs;
}

function LeadCharts({ samples }: { samples: TrialSamples }) {
  const { t } = useTranslation();
  const time = samples.columns["t"] ?? [];
  const pairs = referencePairs(samples);
  const stimulation = Object.keys(samples.columns).filter(
    (k) => k.startsWith("pw_") || (samples.schema[k]?.[0] ?? "") === "us",
  );
  return (
    <section className="card" aria-labelledby="lead-title" data-testid="trial-lead">
      <h2 id="lead-title">{t("trial.leadTitle")}</h2>
      {pairs.length === 0 && <p className="muted">{t("trial.noReference")}</p>}
      <div className="chart-pair">
        {pairs.map(([ref, actual]) => {
          const [unit = ""] = samples.schema[actual] ?? [];
          return (
            <div key={ref}>
              <h3>
                {t("trial.refVsActual", { name: actual })} <span className="muted">{unit}</span>
              </h3>
              <LineChart
                testId={`lead-${actual}`}
                ariaLabel={t("trial.refVsActual", { name: actual })}
                xs={time}
                ys={samples.columns[actual] ?? []}
                extra={[
                  { label: t("trial.reference"), ys: samples.columns[ref] ?? [], color: "#52606d", dash: true },
                ]}
                xLabel={t("chart.timeAxis")}
                yLabel={unit}
                seriesLabel={t("trial.actual")}
                color="#0b5cad"
                height={220}
              />
            </div>
          );
        })}
        {stimulation.map((name) => {
          const [unit = ""] = samples.schema[name] ?? [];
          return (
            <div key={name}>
              <h3>
                {t("trial.stimulation", { name })} <span className="muted">{unit}</span>
              </h3>
              <LineChart
                testId={`lead-${name}`}
                ariaLabel={t("trial.stimulation", { name })}
                xs={time}
                ys={samples.columns[name] ?? []}
                xLabel={t("chart.timeAxis")}
                yLabel={unit}
                seriesLabel={name}
                color="#b3261e"
                height={220}
              />
            </div>
          );
        })}
      </div>
    </section>
  );
}

function SampleCharts({ samples }: { samples: TrialSamples }) {
  const { t: tr } = useTranslation();
  const t = samples.columns["t"] ?? [];
  const names = Object.keys(samples.columns).filter((k) => k !== "t");
  return (
    <details className="card charts fold" data-testid="all-channels">
      <summary>
        {tr("trial.allChannels", { n: names.length })}{" "}
        <span className="muted">{tr("trial.stored", { n: samples.n_samples, stride: samples.stride })}</span>
      </summary>
      <div className="sample-grid">
        {names.map((name, k) => {
          const [unit = "", meaning = ""] = samples.schema[name] ?? [];
          return (
            <div key={name} title={meaning}>
              <h3>
                {name} <span className="muted">{unit}</span>
              </h3>
              <LineChart
                testId={`sample-${name}`}
                ariaLabel={`${name}: ${meaning}`}
                xs={t}
                ys={samples.columns[name] ?? []}
                xLabel={tr("chart.timeAxis")}
                yLabel={unit}
                seriesLabel={name}
                color={COLOURS[k % COLOURS.length] ?? "#0b5cad"}
                height={180}
              />
            </div>
          );
        })}
      </div>
    </details>
  );
}

function TrialBody({ sessionId, index }: { sessionId: number; index: number }) {
  const { t } = useTranslation();
  const session = useSession(sessionId);
  const trials = useTrials(sessionId);
  const samples = useTrialSamples(sessionId, index);
  const trial = trials.data?.data.find((t) => t.index === index);
  const view = session.data ? stationViews[session.data.kind] : undefined;
  const Extra = view?.TrialExtra;
  const declared = new Map(
    (useProtocols().data?.data.find((p) => p.kind === session.data?.kind)?.metrics ?? []).map((m) => [m.name, m]),
  );

  if (trials.isPending || session.isPending) return <p className="page-status">{t("trial.loading")}</p>;
  if (!trial) {
    return (
      <p role="alert" className="error">
        {t("trial.missing", { id: sessionId, n: index + 1 })}
      </p>
    );
  }
  const metrics = Object.entries(trial.metrics ?? {});
  return (
    <div className="stack">
      <p>
        <Link to={`/sessions/${sessionId}`}>{t("trial.back", { id: sessionId })}</Link>
      </p>
      <section className="card" aria-labelledby="trial-title">
        <h1 id="trial-title">
          {t("trial.title", { n: index + 1 })} <span className="muted">{session.data?.kind} · {trial.label}</span>
        </h1>
        <table className="table compact" data-testid="trial-headline">
          <tbody>
            <tr>
              <th scope="row">{t("trial.rms")}</th>
              <td className="num">
                {fmtNum(trial.rms_error, 4)} {trial.error_unit}
              </td>
            </tr>
            <tr>
              <th scope="row">{t("trial.duration")}</th>
              <td className="num">{fmtNum(trial.duration_s, 2)} s</td>
            </tr>
          </tbody>
        </table>
        {trial.timing && (
          <p className="muted" data-testid="trial-timing">
            {t("trial.timing", {
              p50: fmtNum(trial.timing.lateness_p50_ms, 1),
              p99: fmtNum(trial.timing.lateness_p99_ms, 1),
              max: fmtNum(trial.timing.lateness_max_ms, 1),
              missed: fmtNum(trial.timing.missed_deadlines, 0),
              ticks: fmtNum(trial.timing.ticks, 0),
            })}
          </p>
        )}
      </section>
      {samples.isError && (
        <p role="alert" className="error">
          {t("trial.samplesError", { message: samples.error.message })}
        </p>
      )}
      {samples.data && <LeadCharts samples={samples.data} />}
      {metrics.length > 0 && (
        <details className="card fold" data-testid="trial-metrics-fold">
          <summary>{t("trial.allMetrics", { n: metrics.length })}</summary>
          <table className="table compact" data-testid="trial-metrics">
            <tbody>
              {metrics.map(([k, v]) => {
                const m = declared.get(k);
                return (
                  <tr key={k}>
                    <th scope="row" title={m?.meaning || k}>
                      {m?.label ?? k}
                    </th>
                    <td className="num">
                      {fmtNum(v, 4)} {m && m.unit !== "1" ? m.unit : ""}
                    </td>
                  </tr>
                );
              })}
            </tbody>
          </table>
        </details>
      )}
      {samples.data && Extra && (
        <section className="card" aria-labelledby="station-plots">
          <h2 id="station-plots">{t("trial.stationPlots")}</h2>
          <Extra samples={samples.data} />
        </section>
      )}
      {samples.data && <SampleCharts samples={samples.data} />}
      <ReplayPanel sessionId={sessionId} index={index} />
    </div>
  );
}

export default function TrialPage() {
  const params = useParams();
  const id = parseId(params.id);
  const index = parseId(params.index);
  if (!Number.isFinite(id) || !Number.isFinite(index)) {
    return <p className="error">{i18n.t("trial.invalid")}</p>;
  }
  return <TrialBody key={`${id}-${index}`} sessionId={id} index={index} />;
}
