// One stored trial: its metrics and plots of its sample columns, plus the
// station's own plots (stations/index.ts) when it has any.
import { Link, useParams } from "react-router-dom";
import { useSession, useTrialSamples, useTrials, type TrialSamples } from "../api/queries";
import LineChart from "../components/LineChart";
import ReplayPanel from "../components/ReplayPanel";
import { fmtNum, parseId } from "../format";
import { stationViews } from "../stations";

const COLOURS = ["#0b5cad", "#b3261e", "#2f855a", "#6b46c1", "#c05621", "#2c7a7b"];

function SampleCharts({ samples }: { samples: TrialSamples }) {
  const t = samples.columns["t"] ?? [];
  const names = Object.keys(samples.columns).filter((k) => k !== "t");
  return (
    <section className="card charts" aria-labelledby="samples-title">
      <h2 id="samples-title">
        Samples <span className="muted">({samples.n_samples} stored, every {samples.stride})</span>
      </h2>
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
                xLabel="t (s)"
                yLabel={unit}
                seriesLabel={name}
                color={COLOURS[k % COLOURS.length] ?? "#0b5cad"}
                height={140}
              />
            </div>
          );
        })}
      </div>
    </section>
  );
}

function TrialBody({ sessionId, index }: { sessionId: number; index: number }) {
  const session = useSession(sessionId);
  const trials = useTrials(sessionId);
  const samples = useTrialSamples(sessionId, index);
  const trial = trials.data?.data.find((t) => t.index === index);
  const view = session.data ? stationViews[session.data.kind] : undefined;
  const Extra = view?.TrialExtra;

  if (trials.isPending || session.isPending) return <p className="page-status">Loading trial…</p>;
  if (!trial) {
    return (
      <p role="alert" className="error">
        Session {sessionId} has no trial {index + 1}.
      </p>
    );
  }
  const metrics = Object.entries(trial.metrics ?? {});
  return (
    <div className="stack">
      <p>
        <Link to={`/sessions/${sessionId}`}>← Session #{sessionId}</Link>
      </p>
      <section className="card" aria-labelledby="trial-title">
        <h1 id="trial-title">
          Trial {index + 1} <span className="muted">{session.data?.kind} · {trial.label}</span>
        </h1>
        <table className="table compact" data-testid="trial-metrics">
          <tbody>
            <tr>
              <th scope="row">rms_error</th>
              <td className="num">
                {fmtNum(trial.rms_error, 4)} {trial.error_unit}
              </td>
            </tr>
            <tr>
              <th scope="row">duration</th>
              <td className="num">{fmtNum(trial.duration_s, 2)} s</td>
            </tr>
            {metrics.map(([k, v]) => (
              <tr key={k}>
                <th scope="row">{k}</th>
                <td className="num">{fmtNum(v, 4)}</td>
              </tr>
            ))}
          </tbody>
        </table>
        {trial.timing && (
          <p className="muted" data-testid="trial-timing">
            Control timing: tick lateness p50 {fmtNum(trial.timing.lateness_p50_ms, 1)} ms, p99{" "}
            {fmtNum(trial.timing.lateness_p99_ms, 1)} ms, max {fmtNum(trial.timing.lateness_max_ms, 1)}{" "}
            ms; {fmtNum(trial.timing.missed_deadlines, 0)} missed deadlines of{" "}
            {fmtNum(trial.timing.ticks, 0)} ticks.
          </p>
        )}
      </section>
      {samples.isError && (
        <p role="alert" className="error">
          Could not load the samples: {samples.error.message}
        </p>
      )}
      {samples.data && Extra && (
        <section className="card" aria-labelledby="station-plots">
          <h2 id="station-plots">Station plots</h2>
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
    return <p className="error">Invalid session or trial.</p>;
  }
  return <TrialBody key={`${id}-${index}`} sessionId={id} index={index} />;
}
