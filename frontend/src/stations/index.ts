// Station-specific views, keyed by session kind. A station may add plots to the
// live panel (from the stream's frames) and to the trial page (from its samples).
import type { FC } from "react";
import type { LiveFrame, TrialSamples } from "../api/queries";
import { exo3dFesView } from "./exo3d_fes";
import { planarFesView } from "./planar_fes";
import { planarHybridView } from "./planar_hybrid";

export interface LiveExtraProps {
  /** Frames of the current trial, oldest first. */
  frames: LiveFrame[];
}

export interface TrialExtraProps {
  samples: TrialSamples;
}

export interface StationView {
  LiveExtra?: FC<LiveExtraProps>;
  TrialExtra?: FC<TrialExtraProps>;
}

export const stationViews: Record<string, StationView> = {
  exo3d_fes: exo3dFesView,
  planar_fes: planarFesView,
  planar_hybrid: planarHybridView,
};
