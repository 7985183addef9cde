import { useMemo, useState, type FormEvent } from "react";
import { useTranslation } from "react-i18next";
import type { ApiError } from "../../api/client";
import type { AssessmentRead, InstrumentInfo, Phase } from "../../api/clinical";
import { aratShortcut, fmaAvAllowed, totals, type Scores } from "./scoring";

export interface AssessmentValues {
  assessed_on: string;
  assessor: string;
  phase: Phase;
  arm: "left" | "right";
  items: Record<string, number | null>;
  notes: string;
  reason?: string;
}

const PHASES: Phase[] = ["baseline", "interim", "discharge", "follow_up"];
const AV = "A.V.normal_reflex_activity";

/** Item-by-item entry: one <select> per item (keyboard: Tab, arrows, digits), live total. */
export default function AssessmentForm(props: {
  info: InstrumentInfo;
  initial?: AssessmentRead;
  defaultArm: "left" | "right";
  correction?: boolean;
  pending: boolean;
  error: ApiError | null;
  onSubmit: (values: AssessmentValues) => void;
}) {
  const { info, initial } = props;
  const { t } = useTranslation();
  const [scores, setScores] = useState<Scores>(() => ({ ...(initial?.items ?? {}) }));
  const [assessedOn, setAssessedOn] = useState(initial?.assessed_on ?? new Date().toISOString().slice(0, 10));
  const [assessor, setAssessor] = useState(initial?.assessor ?? "");
  const [phase, setPhase] = useState<Phase>(initial?.phase ?? "baseline");
  const [arm, setArm] = useState<"left" | "right">(initial?.arm ?? props.defaultArm);
  const [notes, setNotes] = useState(initial?.notes ?? "");
  const [reason, setReason] = useState("");
  const live = useMemo(() => totals(info, scores), [info, scores]);
  const avAllowed = info.instrument !== "fmaue" || fmaAvAllowed(scores);
  const itemErrors = props.error?.fieldErrors ?? {};

  const set = (key: string, raw: string) =>
    setScores((s) => ({ ...s, [key]: raw === "" ? null : Number(raw) }));

  function submit(e: FormEvent) {
    e.preventDefault();
    const items: Record<string, number | null> = {};
    for (const item of info.items) {
      const v = scores[item.key];
      if (typeof v === "number") items[item.key] = v;
    }
    if (info.instrument === "fmaue" && !avAllowed) items[AV] = 0;
    props.onSubmit({ assessed_on: assessedOn, assessor, phase, arm, items, notes, reason });
  }

  const groups = Object.entries(info.groups);
  return (
    <form className="stack assessment-form" onSubmit={submit} data-testid={`form-${info.instrument}`}>
      <div className="row">
        <label>
          {t("assessments.date")} <input type="date" value={assessedOn} required onChange={(e) => setAssessedOn(e.target.value)} data-testid="assessment-date" />
        </label>
        <label>
          {t("assessments.assessor")} <input value={assessor} required maxLength={120} onChange={(e) => setAssessor(e.target.value)} data-testid="assessment-assessor" />
        </label>
        <label>
          {t("assessments.phase")}
          <select value={phase} onChange={(e) => setPhase(e.target.value as Phase)} data-testid="assessment-phase">
            {PHASES.map((p) => (
              <option key={p} value={p}>{t(`assessments.phases.${p}`)}</option>
            ))}
          </select>
        </label>
        <label>
          {t("assessments.arm")}
          <select value={arm} onChange={(e) => setArm(e.target.value as "left" | "right")} data-testid="assessment-arm">
            <option value="left">{t("common.side.left")}</option>
            <option value="right">{t("common.side.right")}</option>
          </select>
        </label>
      </div>
      {info.instrument === "arat" && (
        <p>
          <button type="button" onClick={() => setScores((s) => aratShortcut(info, s))} data-testid="arat-shortcut">
            {t("assessments.shortcut")}
          </button>{" "}
          <span className="hint">{t("assessments.shortcutHint")}</span>
        </p>
      )}
      {groups.map(([group, label]) => (
        <fieldset key={group}>
          <legend>
            {label}: <span data-testid={`subtotal-${group}`}>{live.groups[group] ?? 0}</span> / {info.group_max[group]}
          </legend>
          <table className="items">
            <tbody>
              {info.items
                .filter((i) => i.group === group)
                .map((item) => {
                  const disabled = item.key === AV && !avAllowed;
                  const err = itemErrors[item.key];
                  return (
                    <tr key={item.key}>
                      <td>
                        <label htmlFor={`item-${item.key}`}>{item.label}</label>
                        <div className="hint">{item.key}</div>
                      </td>
                      <td>
                        <select
                          id={`item-${item.key}`}
                          data-testid={`item-${item.key}`}
                          value={disabled ? "0" : (scores[item.key] ?? "").toString()}
                          disabled={disabled}
                          aria-invalid={err ? true : undefined}
                          onChange={(e) => set(item.key, e.target.value)}
                        >
                          <option value="">–</option>
                          {item.allowed.map((v) => (
                            <option key={v} value={v}>{v}</option>
                          ))}
                        </select>
                        {err && <span className="error" role="alert"> {err.join("; ")}</span>}
                      </td>
                    </tr>
                  );
                })}
            </tbody>
          </table>
        </fieldset>
      ))}
      <label>
        {t("assessments.notes")} <textarea value={notes} maxLength={5000} onChange={(e) => setNotes(e.target.value)} />
      </label>
      {props.correction && (
        <label>
          {t("assessments.reason")}
          <input value={reason} required minLength={3} maxLength={2000} onChange={(e) => setReason(e.target.value)} data-testid="assessment-reason" />
        </label>
      )}
      <p className="total" aria-live="polite">
        {t("assessments.totalLabel")} <strong data-testid="assessment-total">{live.total}</strong> / {info.max_total}
      </p>
      {props.error && (
        <ul role="alert" className="error" data-testid="assessment-error">
          {props.error.messages.map((m) => (
            <li key={m}>{m}</li>
          ))}
        </ul>
      )}
      <button type="submit" disabled={props.pending} data-testid="assessment-save">
        {props.correction ? t("assessments.saveCorrection") : t("assessments.save")}
      </button>
    </form>
  );
}
