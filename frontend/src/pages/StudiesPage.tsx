import { useMemo, useState } from "react";
import { useTranslation } from "react-i18next";
import type { ProtocolInfo, StationPresets } from "../api/client";
import { useMe, usePresets, useProtocols } from "../api/queries";
import { ProtocolFieldGroups, ProtocolInput, valuesFor } from "../components/StartSessionForm";
import { fieldsFromSchema, isSimulationField, parseValues, type FieldSpec } from "../protocolSchema";
import {
  studyUrls,
  useControlStudy,
  useCreateStudy,
  useStudies,
  useStudy,
  useStudyResults,
  type Comparison,
  type OutcomeSummary,
  type StudyCreate,
  type StudyRead,
} from "../api/studies";

const BUILTIN = ["unassisted_error", "fmaue", "arat"];
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];

/** An arm: a station kind and its protocol, edited in the start form's own fields. */
interface ArmDraft {
  name: string;
  kind: string;
  /** a preset of GET /api/presets, DEFAULTS (the kind's defaults) or CUSTOM (edited) */
  preset: string;
  /** the protocol form's values (strings, as the start form keeps them) */
  values: Record<string, string>;
}

const DEFAULTS = "__defaults__";
const CUSTOM = "__custom__";

/** The fields an arm's protocol sets: the kind's schema without the virtual patient's own
 * parameters (a study patient's population draw sets those, as for any simulated patient). */
const armFields = (info: ProtocolInfo | undefined): FieldSpec[] =>
  info ? fieldsFromSchema(info.json_schema).filter((f) => !isSimulationField(f)) : [];

function presetProtocol(stations: StationPresets | undefined, preset: string): Record<string, unknown> {
  return stations?.presets.find((p) => p.name === preset)?.protocol ?? {};
}

function newArm(
  name: string,
  info: ProtocolInfo | undefined,
  stations: StationPresets | undefined,
  preset: string,
  overrides: Record<string, unknown> = {},
): ArmDraft {
  const protocol = preset === DEFAULTS || preset === CUSTOM ? {} : presetProtocol(stations, preset);
  return {
    name,
    kind: info?.kind ?? "",
    preset,
    values: valuesFor(info, armFields(info), { ...protocol, ...overrides }),
  };
}

/** What differs from the kind's defaults, for the arm's one-line summary. */
function armChanges(info: ProtocolInfo | undefined, arm: ArmDraft): string {
  const fields = armFields(info);
  const defaults = valuesFor(info, fields);
  return fields
    .filter((f) => (arm.values[f.name] ?? "") !== (defaults[f.name] ?? ""))
    .map((f) => `${f.name} = ${arm.values[f.name] ?? ""}`)
    .join("; ");
}

/** The start form's protocol fields for one arm (clinical first, the rest folded). */
function ArmProtocolForm({
  arm,
  info,
  stations,
  errors,
  onChange,
}: {
  arm: ArmDraft;
  info: ProtocolInfo | undefined;
  stations: StationPresets | undefined;
  errors: Record<string, string>;
  onChange: (values: Record<string, string>) => void;
}) {
  const { t } = useTranslation();
  const fields = armFields(info);
  const clinicalNames = stations?.clinical_fields ?? fields.map((f) => f.name);
  const clinical = fields.filter((f) => clinicalNames.includes(f.name));
  const research = fields.filter((f) => !clinicalNames.includes(f.name));
  const input = (f: FieldSpec) => (
    <ProtocolInput
      key={f.name}
      field={f}
      value={arm.values[f.name] ?? ""}
      error={errors[f.name]}
      onChange={(v) => onChange({ ...arm.values, [f.name]: v })}
    />
  );
  return (
    <fieldset className="stack" data-testid="study-arm-protocol">
      <legend>{t("studies.armProtocol", { name: arm.name })}</legend>
      <ProtocolFieldGroups clinical={clinical} research={research} input={input} />
    </fieldset>
  );
}

const fmt = (x: number | null | undefined, digits = 3) =>
  x === null || x === undefined ? "–" : Number(x.toPrecision(digits)).toString();

/** Researchers (and admins): define a virtual trial, watch it run, read its results. */
export default function StudiesPage() {
  const { t } = useTranslation();
  const me = useMe();
  const studies = useStudies();
  const [selected, setSelected] = useState<number | null>(null);
  if (me.data && me.data.role !== "researcher" && me.data.role !== "admin") {
    return (
      <section className="card">
        <h1>{t("studies.title")}</h1>
        <p>{t("studies.onlyResearchers")}</p>
      </section>
    );
  }
  const items = studies.data?.items ?? [];
  return (
    <section className="stack">
      <h1>{t("studies.heading")}</h1>
      <StudyForm onCreated={(s) => setSelected(s.id)} />
      <section className="card">
        <h2>{t("studies.title")}</h2>
        <table data-testid="study-list">
          <thead>
            <tr>
              <th>{t("studies.list.id")}</th>
              <th>{t("studies.list.name")}</th>
              <th>{t("studies.list.status")}</th>
              <th>{t("studies.list.sessions")}</th>
            </tr>
          </thead>
          <tbody>
            {items.map((s) => (
              <tr key={s.id}>
                <td>{s.id}</td>
                <td>
                  <button type="button" className="link" onClick={() => setSelected(s.id)}>{s.name}</button>
                </td>
                <td>{t(`status.${s.status}`, { defaultValue: s.status })}</td>
                <td>{s.progress.sessions_done} / {s.progress.sessions_total}</td>
              </tr>
            ))}
          </tbody>
        </table>
      </section>
      {selected !== null && <StudyView id={selected} />}
    </section>
  );
}

function StudyForm({ onCreated }: { onCreated: (s: StudyRead) => void }) {
  const { t } = useTranslation();
  const protocols = useProtocols();
  const presets = usePresets();
  const create = useCreateStudy();
  const kinds = protocols.data?.data ?? [];
  const stationsOf = (kind: string) => presets.data?.data.find((p) => p.kind === kind);
  const [name, setName] = useState("");
  const [preset, setPreset] = useState<"chronic_stroke" | "unimpaired">("chronic_stroke");
  const [seed, setSeed] = useState(1);
  const [nPatients, setNPatients] = useState(6);
  const [sessions, setSessions] = useState(2);
  // null until the catalogue arrives: then two arms of the first kind, its defaults
  const [drafts, setArms] = useState<ArmDraft[] | null>(null);
  const [active, setActive] = useState(0);
  const [armErrors, setArmErrors] = useState<Record<string, string>>({});
  const [outcomes, setOutcomes] = useState<string[]>(["unassisted_error", "fmaue"]);
  const [jsonError, setJsonError] = useState<string | null>(null);
  const first = kinds.find((k) => k.kind === "exo3d_fes") ?? kinds[0];
  const arms: ArmDraft[] =
    drafts ??
    (first
      ? [
          newArm("A", first, stationsOf(first.kind), DEFAULTS, { unassisted_tracking: true }),
          newArm("B", first, stationsOf(first.kind), DEFAULTS, { unassisted_tracking: true }),
        ]
      : []);
  const infoOf = (kind: string) => kinds.find((k) => k.kind === kind);
  const shown = Math.min(active, Math.max(0, arms.length - 1));

  // outcomes every arm's kind offers: its declared metrics, plus the built-in ones
  const offered = useMemo(() => {
    let common = null as Set<string> | null;
    for (const arm of arms) {
      const k = kinds.find((x) => x.kind === arm.kind);
      if (!k) continue;
      const names = new Set(k.metrics.map((m) => m.name));
      if (k.unassisted_tasks.length) names.add("unassisted_error");
      if (names.has("voluntary_capacity")) { names.add("fmaue"); names.add("arat"); }
      const prev: Set<string> | null = common;
      common = prev === null ? names : new Set([...prev].filter((x: string) => names.has(x)));
    }
    const all = [...(common ?? new Set<string>())];
    return [...BUILTIN.filter((b) => all.includes(b)), ...all.filter((x) => !BUILTIN.includes(x)).sort()];
  }, [arms, kinds]);

  const setArm = (i: number, patch: Partial<ArmDraft>) =>
    setArms(arms.map((x, j) => (j === i ? { ...x, ...patch } : x)));
  const chooseKind = (i: number, kind: string) =>
    setArms(arms.map((x, j) => (j === i ? newArm(x.name, infoOf(kind), stationsOf(kind), DEFAULTS) : x)));
  const choosePreset = (i: number, preset: string) =>
    setArms(
      arms.map((x, j) =>
        j === i
          ? preset === CUSTOM
            ? { ...x, preset }
            : newArm(x.name, infoOf(x.kind), stationsOf(x.kind), preset)
          : x,
      ),
    );

  const submit = (e: React.FormEvent) => {
    e.preventDefault();
    setJsonError(null);
    setArmErrors({});
    const parsed: StudyCreate["arms"] = [];
    for (const [i, arm] of arms.entries()) {
      const { values, errors } = parseValues(armFields(infoOf(arm.kind)), arm.values);
      if (Object.keys(errors).length) {
        setActive(i);
        setArmErrors(errors);
        setJsonError(t("studies.armInvalid", { name: arm.name }));
        return;
      }
      parsed.push({ name: arm.name, kind: arm.kind, protocol: values });
    }
    create.mutate(
      {
        name,
        population: { preset, seed, overrides: {} },
        n_patients: nPatients,
        arms: parsed,
        sessions_per_patient: sessions,
        outcomes,
      },
      { onSuccess: onCreated },
    );
  };

  return (
    <form className="card stack" onSubmit={submit} data-testid="study-form">
      <h2>{t("studies.form.title")}</h2>
      <div className="row">
        <label>{t("studies.form.name")} <input value={name} onChange={(e) => setName(e.target.value)} required data-testid="study-name" /></label>
        <label>{t("studies.form.population")}
          <select value={preset} onChange={(e) => setPreset(e.target.value as typeof preset)}>
            <option value="chronic_stroke">{t("studies.form.chronicStroke")}</option>
            <option value="unimpaired">{t("studies.form.unimpaired")}</option>
          </select>
        </label>
        <label>{t("studies.form.seed")} <input type="number" min={0} value={seed} onChange={(e) => setSeed(Number(e.target.value))} data-testid="study-seed" /></label>
        <label>{t("studies.form.patients")} <input type="number" min={2} value={nPatients} onChange={(e) => setNPatients(Number(e.target.value))} data-testid="study-patients" /></label>
        <label>{t("studies.form.sessions")} <input type="number" min={1} value={sessions} onChange={(e) => setSessions(Number(e.target.value))} data-testid="study-sessions" /></label>
      </div>
      <fieldset className="stack" data-testid="study-arms">
        <legend>{t("studies.arms")}</legend>
        {arms.map((arm, i) => {
          const stations = stationsOf(arm.kind);
          const changes = armChanges(infoOf(arm.kind), arm);
          return (
            <div className="row" key={i} data-testid={`study-arm-${i}`}>
              <div className="field">
                <label htmlFor={`study-arm-${i}-name`}>{t("studies.armName")}</label>
                <input
                  id={`study-arm-${i}-name`}
                  data-testid={`study-arm-${i}-name`}
                  value={arm.name}
                  onChange={(e) => setArm(i, { name: e.target.value })}
                />
              </div>
              <div className="field">
                <label htmlFor={`study-arm-${i}-kind`}>{t("start.station")}</label>
                <select
                  id={`study-arm-${i}-kind`}
                  data-testid={`study-arm-${i}-kind`}
                  value={arm.kind}
                  onChange={(e) => chooseKind(i, e.target.value)}
                >
                  {kinds.map((k) => (
                    <option key={k.kind} value={k.kind}>
                      {k.title}
                    </option>
                  ))}
                </select>
              </div>
              <div className="field">
                <label htmlFor={`study-arm-${i}-preset`}>{t("start.preset")}</label>
                <select
                  id={`study-arm-${i}-preset`}
                  data-testid={`study-arm-${i}-preset`}
                  value={arm.preset}
                  onChange={(e) => choosePreset(i, e.target.value)}
                >
                  {(stations?.presets ?? []).map((p) => (
                    <option key={p.name} value={p.name}>
                      {p.title}
                    </option>
                  ))}
                  <option value={DEFAULTS}>{t("start.defaults")}</option>
                  <option value={CUSTOM}>{t("start.custom")}</option>
                </select>
              </div>
              <p className="hint grow" data-testid={`study-arm-${i}-summary`}>
                {changes || t("studies.armAsDefaults")}
              </p>
              <button
                type="button"
                data-testid={`study-arm-${i}-edit`}
                aria-pressed={i === shown}
                onClick={() => setActive(i)}
              >
                {t("studies.armEdit", { name: arm.name })}
              </button>
              {arms.length > 1 && (
                <button
                  type="button"
                  data-testid={`study-arm-${i}-remove`}
                  onClick={() => {
                    setArms(arms.filter((_, j) => j !== i));
                    setActive(0);
                  }}
                >
                  {t("studies.armRemove", { name: arm.name })}
                </button>
              )}
            </div>
          );
        })}
        <div>
          <button
            type="button"
            data-testid="study-arm-add"
            onClick={() => {
              const base = arms[arms.length - 1];
              const next = String.fromCharCode(65 + arms.length);
              setArms([...arms, base ? { ...base, name: next } : newArm(next, first, undefined, DEFAULTS)]);
              setActive(arms.length);
            }}
            disabled={arms.length >= 6 || !first}
          >
            {t("studies.armAdd")}
          </button>
        </div>
        {arms[shown] && (
          <ArmProtocolForm
            key={`${shown}-${arms[shown].kind}`}
            arm={arms[shown]}
            info={infoOf(arms[shown].kind)}
            stations={stationsOf(arms[shown].kind)}
            errors={armErrors}
            onChange={(values) => setArm(shown, { values, preset: CUSTOM })}
          />
        )}
      </fieldset>
      <fieldset>
        <legend>{t("studies.form.outcomes")}</legend>
        {offered.map((o) => (
          <label key={o} className="inline">
            <input
              type="checkbox"
              data-testid={`study-outcome-${o}`}
              checked={outcomes.includes(o)}
              onChange={(e) => setOutcomes((x) => (e.target.checked ? [...x, o] : x.filter((y) => y !== o)))}
            />{" "}
            {o}
          </label>
        ))}
      </fieldset>
      {jsonError && <p role="alert" className="error">{jsonError}</p>}
      {create.error && <p role="alert" className="error">{create.error.message}</p>}
      <div><button type="submit" disabled={create.isPending} data-testid="study-create">{t("studies.form.create")}</button></div>
    </form>
  );
}

function StudyView({ id }: { id: number }) {
  const { t } = useTranslation();
  const study = useStudy(id);
  const control = useControlStudy(id);
  const s = study.data;
  const results = useStudyResults(id, s?.status);
  if (!s) return <section className="card">{t("studies.view.loading", { id })}</section>;
  const p = s.progress;
  const pct = p.sessions_total ? (100 * p.sessions_done) / p.sessions_total : 0;
  const outcomes = s.outcomes;
  const arms = s.arms.map((a) => a.name);
  return (
    <section className="card stack" data-testid="study-view">
      <h2>{s.name} <small data-testid="study-status">({t(`status.${s.status}`, { defaultValue: s.status })})</small></h2>
      <div>
        <progress max={p.sessions_total} value={p.sessions_done} aria-label={t("studies.view.progressLabel")} />{" "}
        <span data-testid="study-progress">
          {t("studies.view.progress", { done: p.sessions_done, total: p.sessions_total })}
        </span>
        {p.rate_sessions_per_s ? ` · ${t("studies.view.rate", { rate: fmt(p.rate_sessions_per_s * 60) })}` : ""}
        {p.eta_s && s.status === "running" ? ` · ${t("studies.view.eta", { minutes: Math.ceil(p.eta_s / 60) })}` : ""}
        {p.sessions_failed ? ` · ${t("studies.view.failed", { n: p.sessions_failed })}` : ""}
        <span className="sr-only">{Math.round(pct)} %</span>
      </div>
      <div className="row">
        {s.status === "running" && <button type="button" onClick={() => control.mutate("pause")}>{t("studies.view.pause")}</button>}
        {s.status === "paused" && <button type="button" onClick={() => control.mutate("resume")}>{t("studies.view.resume")}</button>}
        {(s.status === "running" || s.status === "paused") && (
          <button type="button" onClick={() => control.mutate("cancel")}>{t("studies.view.cancel")}</button>
        )}
        <a href={studyUrls.resultsCsv(id)}>{t("studies.view.resultsCsv")}</a>
        <a href={studyUrls.dictionaryCsv(id)}>{t("studies.view.dictionaryCsv")}</a>
      </div>
      {control.error && <p role="alert" className="error">{control.error.message}</p>}
      {results.data && (
        <>
          {outcomes.map((o) => (
            <OutcomeChart
              key={o}
              outcome={o}
              arms={arms}
              rows={results.data.summaries.filter((r) => r.outcome === o)}
            />
          ))}
          <ForestPlot rows={results.data.comparisons} />
        </>
      )}
    </section>
  );
}

/** Mean per arm over sessions (0 = baseline) with its 95 % CI band. */
function OutcomeChart({ outcome, arms, rows }: { outcome: string; arms: string[]; rows: OutcomeSummary[] }) {
  const { t } = useTranslation();
  const W = 420, H = 200, L = 50, B = 30, T = 20;
  const have = rows.filter((r) => r.mean !== null);
  if (!have.length) return null;
  const lo = Math.min(...have.map((r) => r.ci_low ?? r.mean ?? 0));
  const hi = Math.max(...have.map((r) => r.ci_high ?? r.mean ?? 0));
  const kMax = Math.max(1, ...rows.map((r) => r.session));
  const x = (k: number) => L + ((W - L - 10) * k) / kMax;
  const y = (v: number) => T + (H - T - B) * (1 - (hi === lo ? 0.5 : (v - lo) / (hi - lo)));
  const unit = rows[0]?.unit ?? "";
  return (
    <figure data-testid={`study-chart-${outcome}`}>
      <figcaption>
        {unit ? t("studies.chart.captionUnit", { outcome, unit }) : t("studies.chart.caption", { outcome })}
      </figcaption>
      <svg width={W} height={H} role="img" aria-label={t("studies.chart.label", { outcome })}>
        <line x1={L} y1={H - B} x2={W - 10} y2={H - B} stroke="#888" />
        <line x1={L} y1={T} x2={L} y2={H - B} stroke="#888" />
        <text x={4} y={T + 4} fontSize={10}>{fmt(hi)}</text>
        <text x={4} y={H - B} fontSize={10}>{fmt(lo)}</text>
        {Array.from({ length: kMax + 1 }, (_, k) => (
          <text key={k} x={x(k) - 3} y={H - 12} fontSize={10}>{k === 0 ? t("studies.chart.baselineTick") : k}</text>
        ))}
        {arms.map((arm, i) => {
          const pts = rows.filter((r) => r.arm === arm && r.mean !== null).sort((a, b) => a.session - b.session);
          const band = pts.filter((r) => r.ci_low !== null && r.ci_high !== null);
          const colour = COLOURS[i % COLOURS.length];
          const poly = [
            ...band.map((r) => `${x(r.session)},${y(r.ci_high as number)}`),
            ...[...band].reverse().map((r) => `${x(r.session)},${y(r.ci_low as number)}`),
          ].join(" ");
          return (
            <g key={arm} data-testid={`ci-band-${outcome}-${arm}`}>
              {band.length > 1 && <polygon points={poly} fill={colour} opacity={0.15} />}
              <polyline points={pts.map((r) => `${x(r.session)},${y(r.mean as number)}`).join(" ")} fill="none" stroke={colour} strokeWidth={2} />
              <text x={W - 90} y={T + 12 * i} fontSize={10} fill={colour}>{arm}</text>
            </g>
          );
        })}
      </svg>
    </figure>
  );
}

/** Differences between arms (each against the reference), with 95 % CI and Welch's p. */
function ForestPlot({ rows }: { rows: Comparison[] }) {
  const { t } = useTranslation();
  const shown = rows.filter((r) => r.difference !== null);
  if (!shown.length) return null;
  const W = 420, row = 22, L = 10;
  return (
    <figure data-testid="study-forest">
      <figcaption>{t("studies.forest.caption", { test: shown[0]?.test ?? "" })}</figcaption>
      <table>
        <thead>
          <tr>
            <th>{t("studies.forest.outcome")}</th>
            <th>{t("studies.forest.measure")}</th>
            <th>{t("studies.forest.arms")}</th>
            <th>{t("studies.forest.difference")}</th>
            <th>{t("studies.forest.ci")}</th>
            <th>{t("studies.forest.p")}</th>
            <th>
              <span className="sr-only">{t("studies.forest.plot")}</span>
            </th>
          </tr>
        </thead>
        <tbody>
          {shown.map((r, i) => {
            const lo = r.ci_low ?? (r.difference as number);
            const hi = r.ci_high ?? (r.difference as number);
            const span = Math.max(Math.abs(lo), Math.abs(hi), 1e-12);
            const sx = (v: number) => L + ((W / 2 - L) * (v / span + 1)) / 1;
            return (
              <tr key={i} data-testid="study-difference">
                <td>{r.outcome}</td>
                <td>{r.measure.replace(/_/g, " ")}</td>
                <td>{r.arm} − {r.reference}</td>
                <td>{fmt(r.difference)} {r.unit}</td>
                <td>[{fmt(r.ci_low)}, {fmt(r.ci_high)}]</td>
                <td>{fmt(r.p_value, 2)}</td>
                <td>
                  <svg width={W / 2 + 2 * L} height={row} aria-hidden="true">
                    <line x1={sx(0)} y1={0} x2={sx(0)} y2={row} stroke="#888" strokeDasharray="2 2" />
                    <line x1={sx(lo)} y1={row / 2} x2={sx(hi)} y2={row / 2} stroke="#333" />
                    <rect x={sx(r.difference as number) - 3} y={row / 2 - 3} width={6} height={6} fill="#333" />
                  </svg>
                </td>
              </tr>
            );
          })}
        </tbody>
      </table>
    </figure>
  );
}
