// exo3d_fes (paper 003, 3-D): RMS error of the two stimulated joints per trial (eq. 20),
// shoulder b and elbow e, and a trial's measured angles against their references (Fig. 20).
import { useParams } from "react-router-dom";
import type { TrialSamples } from "../api/queries";
import { useTrials } from "../api/queries";
import LineChart from "../components/LineChart";
import type { StationView } from "./index";

const JOINTS = [
  { key: "b", name: "shoulder (b, anterior deltoid)", color: "#0b5cad" },
  { key: "e", name: "elbow (e, triceps)", color: "#b3261e" },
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
          ariaLabel={`RMS error of the ${j.name} per assisted trial`}
          xs={assisted.map((t) => t.index + 1)}
          ys={assisted.map((t) => t.joint_rms_error?.[j.key] ?? Number.NaN)}
          xLabel="trial"
          yLabel={`RMS ${j.key} (rad)`}
          seriesLabel={j.name}
          color={j.color}
          height={150}
          points
          integerX
        />
      ))}
    </div>
  );
}

function TrialExtra({ samples }: { samples: TrialSamples }) {
  const params = useParams();
  const t = samples.columns.t ?? [];
  return (
    <div className="stack">
      {JOINTS.map((j) => (
        <LineChart
          key={j.key}
          testId={`exo3d-angle-${j.key}`}
          ariaLabel={`Tracking error of the ${j.name} in this trial`}
          xs={t}
          ys={(samples.columns[`q_ref_${j.key}`] ?? []).map(
            (r, i) => r - (samples.columns[`q_${j.key}`]?.[i] ?? Number.NaN),
          )}
          xLabel="t (s)"
          yLabel={`error ${j.key} (rad)`}
          seriesLabel={`q*_${j.key} - q_${j.key}`}
          color={j.color}
          height={150}
        />
      ))}
      <RmsByTrial sessionId={Number(params.id)} />
    </div>
  );
}

export const exo3dFesView: StationView = { TrialExtra };
