// planar_hybrid (paper 001): the four plots of Fig. 12 — path over the target,
// speed, tangential force and normal force — live and for a stored trial.
import type { LiveFrame, TrialSamples } from "../api/queries";
import i18n from "../i18n";
import LineChart from "../components/LineChart";
import type { StationView } from "./index";
import XYPlot from "./XYPlot";

interface Fig12Data {
  t: number[];
  x: number[];
  y: number[];
  targetX: number[];
  targetY: number[];
  speed: number[];
  forceT: number[];
  forceDesired: number[];
  forceN: number[];
}

function Fig12({ d, prefix }: { d: Fig12Data; prefix: string }) {
  return (
    <div className="fig12" data-testid={`${prefix}-fig12`}>
      <XYPlot
        testId={`${prefix}-path`}
        ariaLabel={i18n.t("planarHybrid.pathLabel")}
        unit="cm"
        series={[
          { label: i18n.t("planarHybrid.planned"), xs: d.targetX, ys: d.targetY, color: "#9aa5b1", dashed: true },
          { label: i18n.t("planarHybrid.endPoint"), xs: d.x, ys: d.y, color: "#0b5cad" },
        ]}
      />
      <LineChart
        testId={`${prefix}-speed`}
        ariaLabel={i18n.t("planarHybrid.speedLabel")}
        xs={d.t}
        ys={d.speed}
        xLabel={i18n.t("live.timeAxis")}
        yLabel={i18n.t("planarHybrid.speedAxis")}
        seriesLabel={i18n.t("planarHybrid.speed")}
        color="#2f855a"
        height={160}
      />
      <LineChart
        testId={`${prefix}-force-t`}
        ariaLabel={i18n.t("planarHybrid.tangentialLabel")}
        xs={d.t}
        ys={d.forceT}
        xLabel={i18n.t("live.timeAxis")}
        yLabel={i18n.t("planarHybrid.tangentialAxis")}
        seriesLabel={tangentialLabel(d.forceDesired)}
        color="#b3261e"
        height={160}
      />
      <LineChart
        testId={`${prefix}-force-n`}
        ariaLabel={i18n.t("planarHybrid.normalLabel")}
        xs={d.t}
        ys={d.forceN}
        xLabel={i18n.t("live.timeAxis")}
        yLabel={i18n.t("planarHybrid.normalAxis")}
        seriesLabel={i18n.t("planarHybrid.normal")}
        color="#6b46c1"
        height={160}
      />
    </div>
  );
}

/** "tangential (set -10.0 N)" for a set load (active mode); only "tangential" while
 * nothing is known yet or when the desired force varies (the guide of the robot-alone
 * and passive modes). The label changes at most a few times per trial, so the chart,
 * which is rebuilt when its labels change, is not rebuilt every frame. */
function tangentialLabel(desired: number[]): string {
  const known = desired.filter(Number.isFinite);
  const first = known[0];
  if (first === undefined || known.some((v) => Math.abs(v - first) > 0.05)) return i18n.t("planarHybrid.tangential");
  return i18n.t("planarHybrid.tangentialSet", { force: first.toFixed(1) });
}

function fromFrames(frames: LiveFrame[]): Fig12Data {
  const c = (k: string) => frames.map((f) => f.telemetry?.[k] ?? f.commands?.[k] ?? Number.NaN);
  return {
    t: frames.map((f) => f.t),
    x: c("x_cm"),
    y: c("y_cm"),
    targetX: c("target_x_cm"),
    targetY: c("target_y_cm"),
    speed: c("speed_cm_s"),
    forceT: c("force_t_n"),
    forceDesired: c("force_desired_n"),
    forceN: c("force_n_n").map(Math.abs),
  };
}

function fromSamples(s: TrialSamples): Fig12Data {
  const col = (k: string) => s.columns[k] ?? [];
  const cm = (k: string) => col(k).map((v) => 100 * v);
  return {
    t: col("t"),
    x: cm("x"),
    y: cm("y"),
    targetX: cm("path_x"),
    targetY: cm("path_y"),
    speed: cm("speed_m_s"),
    forceT: col("force_t_n"),
    forceDesired: col("force_desired_n"),
    forceN: col("force_n_n").map(Math.abs),
  };
}

export const planarHybridView: StationView = {
  LiveExtra: ({ frames }) => <Fig12 d={fromFrames(frames)} prefix="live" />,
  TrialExtra: ({ samples }) => <Fig12 d={fromSamples(samples)} prefix="trial" />,
};
