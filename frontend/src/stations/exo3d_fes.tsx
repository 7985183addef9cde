// exo3d_fes (paper 003, 3-D): RMS error of the two stimulated joints per trial (eq. 20),
// shoulder b and elbow e, and a trial's measured angles against their references (Fig. 20).
import { useParams } from "react-router-dom";
import i18n from "../i18n";
import type { TrialSamples } from "../api/queries";
import { useTrials } from "../api/queries";
import LineChart from "../components/LineChart";
import type { LiveExtraProps, StationView } from "./index";

const JOINTS = [
  { key: "b", name: () => i18n.t("exo3d.shoulder"), color: "#0b5cad" },
  { key: "e", name: () => i18n.t("exo3d.elbow"), color: "#b3261e" },
] as const;

function RmsByTrial({ sessionId }: { sessionId: number }) {
  const trials = useTrials(sessionId);
  const assisted = (trials.data?.data ?? []).filter((t) => t.label === "assisted");
  return (
    <div className="stack" data-testid="exo3d-rms-by-trial">
      {JOINTS.map((j) => (
        <LineChart
          key={j.key}
          testId={`exo3d-rms-${j.key}`}
          ariaLabel={i18n.t("exo3d.rmsLabel", { joint: j.name() })}
          xs={assisted.map((t) => t.index + 1)}
          ys={assisted.map((t) => t.joint_rms_error?.[j.key] ?? Number.NaN)}
          xLabel={i18n.t("live.trialAxis")}
          yLabel={i18n.t("exo3d.rmsAxis", { key: j.key })}
          seriesLabel={j.name()}
          color={j.color}
          height={150}
          points
          integerX
        />
      ))}
    </div>
  );
}

/** Each stimulated joint's error q*_j - q_j over a trial (the trial page's samples or
 * the live frames). */
function JointErrors({
  t,
  errors,
  testPrefix,
}: {
  t: number[];
  errors: Record<(typeof JOINTS)[number]["key"], number[]>;
  testPrefix: string;
}) {
  return (
    <>
      {JOINTS.map((j) => (
        <LineChart
          key={j.key}
          testId={`${testPrefix}-${j.key}`}
          ariaLabel={i18n.t("exo3d.errorLabel", { joint: j.name() })}
          xs={t}
          ys={errors[j.key]}
          xLabel={i18n.t("live.timeAxis")}
          yLabel={i18n.t("exo3d.errorAxis", { key: j.key })}
          seriesLabel={`q*_${j.key} - q_${j.key}`}
          color={j.color}
          height={150}
        />
      ))}
    </>
  );
}

function TrialExtra({ samples }: { samples: TrialSamples }) {
  const params = useParams();
  const c = samples.columns;
  const error = (k: string) => (c[`q_ref_${k}`] ?? []).map((r, i) => r - (c[`q_${k}`]?.[i] ?? Number.NaN));
  return (
    <div className="stack">
      <JointErrors t={c.t ?? []} errors={{ b: error("b"), e: error("e") }} testPrefix="exo3d-angle" />
      <RmsByTrial sessionId={Number(params.id)} />
    </div>
  );
}

function LiveExtra({ frames }: LiveExtraProps) {
  const error = (k: string) => frames.map((f) => f.telemetry?.[`error_${k}_rad`] ?? Number.NaN);
  return (
    <div className="stack" data-testid="live-exo3d">
      <JointErrors t={frames.map((f) => f.t)} errors={{ b: error("b"), e: error("e") }} testPrefix="live-exo3d-error" />
    </div>
  );
}

export const exo3dFesView: StationView = { TrialExtra, LiveExtra };
