import { useTranslation } from "react-i18next";
import { useCallback, useState, type ReactNode } from "react";
import type { TrialRead } from "../api/client";
import { useLiveSession, type LiveFrame, type LiveMessage } from "../api/queries";
import { fmtNum } from "../format";
import { stationViews } from "../stations";
import LineChart from "./LineChart";

const MAX_POINTS = 600;

interface Trace {
  trial: number | null;
  xs: number[];
  ys: number[];
}

const EMPTY: Trace = { trial: null, xs: [], ys: [] };

/** Frames of the current trial (for station plots), at most MAX_POINTS. */
function appendRaw(frames: LiveFrame[], f: LiveFrame): LiveFrame[] {
  const last = frames[frames.length - 1];
  if (last && (last.trial !== f.trial || f.t < last.t)) return [f];
  if (last && f.t === last.t) return frames;
  const kept = frames.length >= MAX_POINTS ? frames.slice(1 - MAX_POINTS) : frames.slice();
  kept.push(f);
  return kept;
}

function appendFrame(trace: Trace, f: LiveFrame): Trace {
  if (!Number.isFinite(f.t) || !Number.isFinite(f.error)) return trace;
  const last = trace.xs[trace.xs.length - 1];
  // New trial (or restarted stream): start a fresh trace.
  if (trace.trial !== f.trial || (last !== undefined && f.t < last)) {
    return { trial: f.trial, xs: [f.t], ys: [f.error] };
  }
  if (last !== undefined && f.t === last) return trace;
  const xs = trace.xs.length >= MAX_POINTS ? trace.xs.slice(1 - MAX_POINTS) : trace.xs.slice();
  const ys = trace.ys.length >= MAX_POINTS ? trace.ys.slice(1 - MAX_POINTS) : trace.ys.slice();
  xs.push(f.t);
  ys.push(f.error);
  return { trial: f.trial, xs, ys };
}

/** A frame's named numbers (what the station applied, or what it measured). */
function Values({ caption, rows, testId }: { caption: string; rows: [string, number][]; testId: string }) {
  if (rows.length === 0) return null;
  return (
    <table className="table compact" data-testid={testId}>
      <caption>{caption}</caption>
      <tbody>
        {rows.map(([k, v]) => (
          <tr key={k}>
            <th scope="row">{k}</th>
            <td className="num">{fmtNum(v, 3)}</td>
          </tr>
        ))}
      </tbody>
    </table>
  );
}

function Readout({ frame, unit, active }: { frame: LiveFrame | null; unit: string; active: boolean }) {
  const { t } = useTranslation();
  if (!frame) {
    return <p className="muted">{active ? t("live.waiting") : t("live.notRunning")}</p>;
  }
  const commands = Object.entries(frame.commands ?? {});
  const telemetry = Object.entries(frame.telemetry ?? {});
  return (
    <div data-testid="live-readout">
      <dl className="facts compact">
        <div>
          <dt>{t("live.trial")}</dt>
          <dd data-testid="live-trial">{frame.trial + 1}</dd>
        </div>
        <div>
          <dt>{t("live.phase")}</dt>
          <dd data-testid="live-phase">{frame.phase}</dd>
        </div>
        <div>
          <dt>{t("live.time")}</dt>
          <dd>{t("live.seconds", { value: fmtNum(frame.t, 2) })}</dd>
        </div>
        <div>
          <dt>{t("live.error")}</dt>
          <dd data-testid="live-error">
            {fmtNum(frame.error, 4)} {unit}
          </dd>
        </div>
      </dl>
      <Values caption={t("live.commands")} rows={commands} testId="live-commands" />
      <Values caption={t("live.measured")} rows={telemetry} testId="live-telemetry" />
    </div>
  );
}

export default function LivePanel({
  sessionId,
  active,
  unit,
  trials,
  trialsTotal,
  viewer,
  kind,
}: {
  sessionId: number;
  active: boolean;
  unit: string;
  trials: TrialRead[];
  trialsTotal: number;
  /** The 3-D view, laid out next to the readout. */
  viewer: ReactNode;
  /** Session kind: picks the station's extra live plots (stations/index.ts). */
  kind?: string;
}) {
  const [trace, setTrace] = useState<Trace>(EMPTY);
  const [frame, setFrame] = useState<LiveFrame | null>(null);
  const [frames, setFrames] = useState<LiveFrame[]>([]);
  const LiveExtra = kind ? stationViews[kind]?.LiveExtra : undefined;
  const onMessage = useCallback(
    (msg: LiveMessage) => {
      if (msg.type !== "frame") return;
      setFrame(msg);
      setTrace((old) => appendFrame(old, msg));
      if (LiveExtra && msg.phase !== "rest") setFrames((old) => appendRaw(old, msg));
    },
    [LiveExtra],
  );
  const conn = useLiveSession(sessionId, active, onMessage);
  const { t } = useTranslation();

  // a session that is not running and streamed nothing to this page has no live plots
  const idle = !active && trace.xs.length === 0;
  // an identification trial tracks nothing (its "error" is 0): not a point of this chart
  const sorted = [...trials].filter((t) => t.label !== "identification").sort((a, b) => a.index - b.index);
  const rmsXs = sorted.map((t) => t.index + 1);
  const rmsYs = sorted.map((t) => t.rms_error);

  return (
    <>
      <div className="live-row">
        {viewer}
        {/* focusable: it scrolls, and a keyboard user must be able to scroll it */}
        <section className="card readout" aria-labelledby="live-title" tabIndex={0}>
        <h2 id="live-title">
          {t("live.title")}{" "}
          <span className={`conn conn-${conn}`} data-testid="live-connection">
            {active ? t(`live.conn.${conn}`, { defaultValue: conn }) : t("live.off")}
          </span>
        </h2>
        <Readout frame={frame} unit={unit} active={active} />
        </section>
      </div>
      <section className="card charts" aria-labelledby="charts-title">
        <h2 id="charts-title">
          {trace.trial !== null ? t("live.errorTrial", { n: trace.trial + 1 }) : t("live.errorTitle")}
        </h2>
        {idle ? (
          <p className="muted" data-testid="live-idle">
            {t("live.idle")}
          </p>
        ) : (
          <LineChart
            testId="error-chart"
            ariaLabel={t("live.errorLabel")}
            xs={trace.xs}
            ys={trace.ys}
            xLabel={t("live.timeAxis")}
            yLabel={t("live.errorAxis", { unit })}
            seriesLabel={t("live.errorAxis", { unit })}
            color="#0b5cad"
            height={220}
          />
        )}
        <h3>{t("live.rmsTitle")}</h3>
        <LineChart
          testId="rms-chart"
          ariaLabel={t("live.rmsLabel")}
          xs={rmsXs}
          ys={rmsYs}
          xLabel={t("live.trialAxis")}
          yLabel={t("live.rmsAxis", { unit })}
          seriesLabel={t("live.rmsAxis", { unit })}
          color="#b3261e"
          height={140}
          points
          integerX
          xRange={[0.5, Math.max(trialsTotal, rmsXs.length, 1) + 0.5]}
        />
      </section>
      {LiveExtra && !idle && (
        <section className="card charts" aria-labelledby="station-live-title">
          <h2 id="station-live-title">
            {frames[0] ? t("live.stationTrial", { n: frames[0].trial + 1 }) : t("live.station")}
          </h2>
          <LiveExtra frames={frames} />
        </section>
      )}
    </>
  );
}
