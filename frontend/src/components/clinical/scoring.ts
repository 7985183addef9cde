// Live totals in the browser (the server recomputes and is the authority).
import type { InstrumentInfo } from "../../api/clinical";

export type Scores = Record<string, number | null>;

export function totals(info: InstrumentInfo, scores: Scores): { total: number; groups: Record<string, number> } {
  const groups: Record<string, number> = {};
  let total = 0;
  for (const item of info.items) {
    const v = scores[item.key];
    if (typeof v === "number") {
      groups[item.group] = (groups[item.group] ?? 0) + v;
      total += v;
    }
  }
  return { total, groups };
}

/** Lyle's ARAT shortcut: hardest item 3 -> subtest full; easiest item 0 -> the rest 0. */
export function aratShortcut(info: InstrumentInfo, scores: Scores): Scores {
  const out = { ...scores };
  for (const group of Object.keys(info.groups)) {
    const keys = info.items.filter((i) => i.group === group).map((i) => i.key);
    const [hardest, easiest, ...rest] = keys;
    if (hardest === undefined || easiest === undefined) continue;
    if (out[hardest] === 3) {
      for (const k of [easiest, ...rest]) if (out[k] == null) out[k] = 3;
    } else if (out[easiest] === 0) {
      for (const k of rest) if (out[k] == null) out[k] = 0;
    }
  }
  return out;
}

/** FMA-UE A.V is scored only when A.IV is full (6); otherwise it is 0. */
export function fmaAvAllowed(scores: Scores): boolean {
  const iv = ["A.IV.shoulder_abduction_0_90", "A.IV.shoulder_flexion_90_180", "A.IV.pronation_supination_elbow_0"];
  return iv.every((k) => scores[k] === 2);
}
