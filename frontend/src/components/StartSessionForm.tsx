// Start a session: a clinical preset, the clinical fields only; the controller
// (research) parameters and the virtual patient's own parameters fold away.
// Which fields are clinical is declared in `sim` (GET /api/presets), per kind; the
// virtual patient's own fields carry the schema mark group "simulation". For a
// population patient those are not asked at all: the form shows the patient's draw.
import { useMemo, useState, type FormEvent, type ReactElement } from "react";
import { useTranslation } from "react-i18next";
import { useNavigate } from "react-router-dom";
import type { Pacing, ProtocolInfo, SessionRead, StationPresets } from "../api/client";
import { useCreateSession, usePatient, usePatientSessions, usePresets, useProtocols } from "../api/queries";
import {
  fieldsFromSchema,
  initialValue,
  isSimulationField,
  parseValues,
  type FieldSpec,
} from "../protocolSchema";
import { ErrorMessages } from "./ErrorMessages";

type Values = Record<string, string>;

export function valuesFor(
  info: ProtocolInfo | undefined,
  fields: FieldSpec[],
  overrides: Record<string, unknown> = {},
): Values {
  const out: Values = {};
  const props = (info?.json_schema["properties"] ?? {}) as Record<string, { default?: unknown }>;
  for (const f of fields) {
    const v =
      overrides[f.name] !== undefined
        ? overrides[f.name]
        : info?.defaults[f.name] !== undefined
          ? info.defaults[f.name]
          : props[f.name]?.default;
    out[f.name] = initialValue(f, v);
  }
  return out;
}

function ListEditor({
  field,
  value,
  onChange,
}: {
  field: FieldSpec;
  value: string;
  onChange: (v: string) => void;
}) {
  const { t } = useTranslation();
  let rows: Record<string, unknown>[] = [];
  try {
    const parsed: unknown = JSON.parse(value || "[]");
    if (Array.isArray(parsed)) rows = parsed as Record<string, unknown>[];
  } catch {
    rows = [];
  }
  const items = field.items ?? [];
  const set = (next: Record<string, unknown>[]) => onChange(JSON.stringify(next));
  const typed = (name: string, raw: string): unknown =>
    typeof field.itemDefaults?.[name] === "number" || items.find((i) => i.name === name)?.kind === "integer"
      ? Number(raw)
      : raw;
  return (
    <fieldset className="list-editor" data-testid={`protocol-${field.name}`}>
      <legend>{field.label}</legend>
      {field.description && <p className="hint">{field.description}</p>}
      <ol>
        {rows.map((row, k) => (
          <li key={k} data-testid={`protocol-${field.name}-item`}>
            {items.map((it) => {
              const id = `protocol-${field.name}-${k}-${it.name}`;
              return (
                <span className="field inline" key={it.name}>
                  <label htmlFor={id}>{it.label}</label>
                  <select
                    id={id}
                    value={String(row[it.name] ?? field.itemDefaults?.[it.name] ?? "")}
                    onChange={(e) =>
                      set(rows.map((r, j) => (j === k ? { ...r, [it.name]: typed(it.name, e.target.value) } : r)))
                    }
                  >
                    {(it.options ?? []).map((o) => (
                      <option key={o} value={o}>
                        {o}
                      </option>
                    ))}
                  </select>
                </span>
              );
            })}
            <button
              type="button"
              onClick={() => set(rows.filter((_, j) => j !== k))}
              aria-label={t("start.removeItem", { n: k + 1 })}
            >
              {t("start.remove")}
            </button>
          </li>
        ))}
      </ol>
      <button
        type="button"
        data-testid={`protocol-${field.name}-add`}
        onClick={() => set([...rows, { ...(field.itemDefaults ?? {}) }])}
      >
        {t("start.addItem")}
      </button>
    </fieldset>
  );
}

export function ProtocolInput({
  field,
  value,
  error,
  onChange,
}: {
  field: FieldSpec;
  value: string;
  error?: string;
  onChange: (v: string) => void;
}) {
  const { t } = useTranslation();
  if (field.kind === "list") {
    return (
      <div className="field wide">
        <ListEditor field={field} value={value} onChange={onChange} />
        {error && <span className="field-error">{error}</span>}
      </div>
    );
  }
  const id = `protocol-${field.name}`;
  const descId = field.description || error ? `${id}-desc` : undefined;
  const common = { id, "data-testid": id, name: field.name, "aria-describedby": descId };
  let input;
  if (field.kind === "enum") {
    input = (
      <select {...common} value={value} onChange={(e) => onChange(e.target.value)}>
        {field.nullable && <option value="">{t("start.none")}</option>}
        {(field.options ?? []).map((o) => (
          <option key={o} value={o}>
            {o}
          </option>
        ))}
      </select>
    );
  } else if (field.kind === "boolean") {
    input = (
      <input
        {...common}
        type="checkbox"
        checked={value === "true"}
        onChange={(e) => onChange(e.target.checked ? "true" : "false")}
      />
    );
  } else if (field.kind === "number" || field.kind === "integer") {
    input = (
      <input
        {...common}
        type="number"
        step={field.kind === "integer" ? 1 : "any"}
        min={field.minimum}
        max={field.maximum}
        required={field.required && !field.nullable}
        value={value}
        onChange={(e) => onChange(e.target.value)}
      />
    );
  } else {
    input = <input {...common} type="text" value={value} onChange={(e) => onChange(e.target.value)} />;
  }
  const range =
    field.minimum !== undefined || field.maximum !== undefined
      ? ` (${field.minimum ?? "…"} – ${field.maximum ?? "…"})`
      : "";
  return (
    <div className="field">
      <label htmlFor={id}>
        {field.label}
        {range && <span className="muted">{range}</span>}
      </label>
      {input}
      {(field.description || error) && (
        <span id={descId} className={error ? "field-error" : "hint"}>
          {error ?? field.description}
        </span>
      )}
    </div>
  );
}

/** A simulated patient's population draw, as the patient record stores it. */
interface PopulationDraw {
  preset: string;
  seed: number | null;
  overrides: Record<string, unknown> | null;
}

function VirtualPatientSummary({ draw }: { draw: PopulationDraw }) {
  const { t } = useTranslation();
  const overrides = Object.entries(draw.overrides ?? {});
  return (
    <section className="fold" data-testid="virtual-patient">
      <h3>{t("start.virtualPatient")}</h3>
      <p className="hint">{t("start.virtualPatientHint")}</p>
      <dl>
        <dt>{t("start.populationPreset")}</dt>
        <dd data-testid="virtual-patient-preset">{draw.preset}</dd>
        <dt>{t("start.populationSeed")}</dt>
        <dd data-testid="virtual-patient-seed">{draw.seed ?? "—"}</dd>
        <dt>{t("start.populationOverrides")}</dt>
        <dd data-testid="virtual-patient-overrides">
          {overrides.length === 0
            ? t("start.populationNoOverrides")
            : overrides.map(([k, v]) => `${k} = ${JSON.stringify(v)}`).join("; ")}
        </dd>
      </dl>
    </section>
  );
}

const LAST = "__last__";
const CUSTOM = "__custom__";
const DEFAULTS = "__defaults__";

function ProtocolFields({
  info,
  stationPresets,
  last,
  patientId,
  pacing,
  population,
}: {
  info: ProtocolInfo | undefined;
  stationPresets: StationPresets | undefined;
  last: SessionRead | undefined;
  patientId: number;
  pacing: Pacing;
  /** the patient's population draw when simulated: its simulation fields are not asked */
  population: PopulationDraw | null;
}) {
  const { t } = useTranslation();
  const fields = useMemo(() => {
    const all = info ? fieldsFromSchema(info.json_schema) : [];
    return population ? all.filter((f) => !isSimulationField(f)) : all;
  }, [info, population]);
  const presets = stationPresets?.presets ?? [];
  const initialChoice = last ? LAST : (presets[0]?.name ?? CUSTOM);
  const overridesFor = (choice: string): Record<string, unknown> =>
    choice === LAST && last
      ? last.protocol
      : choice === DEFAULTS
        ? {}
        : (presets.find((p) => p.name === choice)?.protocol ?? {});
  const [choice, setChoice] = useState(initialChoice);
  const [values, setValues] = useState<Values>(() => valuesFor(info, fields, overridesFor(initialChoice)));
  const [localErrors, setLocalErrors] = useState<Record<string, string>>({});
  const create = useCreateSession();
  const navigate = useNavigate();
  const serverErrors = create.error?.fieldErrors ?? {};

  const clinicalNames = stationPresets?.clinical_fields ?? fields.map((f) => f.name);
  const simulationNames = new Set([
    ...(stationPresets?.simulation_fields ?? []),
    ...fields.filter(isSimulationField).map((f) => f.name),
  ]);
  const byName = new Map(fields.map((f) => [f.name, f]));
  const clinical = clinicalNames.map((n) => byName.get(n)).filter((f): f is FieldSpec => !!f);
  const simulation = fields.filter((f) => simulationNames.has(f.name));
  const research = fields.filter((f) => !clinicalNames.includes(f.name) && !simulationNames.has(f.name));

  const applyChoice = (next: string) => {
    setChoice(next);
    if (next !== CUSTOM) setValues(valuesFor(info, fields, overridesFor(next)));
    setLocalErrors({});
  };

  const onSubmit = (e: FormEvent) => {
    e.preventDefault();
    if (!info) return;
    const { values: protocol, errors } = parseValues(fields, values);
    setLocalErrors(errors);
    if (Object.keys(errors).length) return;
    create.mutate(
      { patient_id: patientId, kind: info.kind, pacing, protocol },
      { onSuccess: (s) => navigate(`/sessions/${s.id}`) },
    );
  };

  const input = (f: FieldSpec) => (
    <ProtocolInput
      key={f.name}
      field={f}
      value={values[f.name] ?? ""}
      error={localErrors[f.name] ?? serverErrors[f.name]?.join("; ")}
      onChange={(v) => {
        setChoice(CUSTOM);
        setValues((old) => ({ ...old, [f.name]: v }));
      }}
    />
  );

  return (
    <form onSubmit={onSubmit} aria-label={t("start.formLabel")} noValidate>
      <div className="field">
        <label htmlFor="session-preset">{t("start.preset")}</label>
        <select
          id="session-preset"
          data-testid="session-preset"
          value={choice}
          onChange={(e) => applyChoice(e.target.value)}
        >
          {last && <option value={LAST}>{t("start.lastProtocol", { id: last.id })}</option>}
          {presets.map((p) => (
            <option key={p.name} value={p.name}>
              {p.title}
            </option>
          ))}
          <option value={DEFAULTS}>{t("start.defaults")}</option>
          <option value={CUSTOM}>{t("start.custom")}</option>
        </select>
      </div>
      <ProtocolFieldGroups clinical={clinical} research={research} input={input} />
      {population && <VirtualPatientSummary draw={population} />}
      {simulation.length > 0 && (
        <details className="fold" data-testid="simulation-fields">
          <summary>{t("start.simulation", { n: simulation.length })}</summary>
          <p className="hint">{t("start.simulationHint")}</p>
          <div className="form-grid">{simulation.map(input)}</div>
        </details>
      )}
      <ErrorMessages error={create.error} testId="session-start-error" />
      <div className="actions">
        <button type="button" onClick={() => applyChoice(initialChoice)}>
          {t("start.restore")}
        </button>
        <button
          type="submit"
          className="primary"
          data-testid="session-start"
          disabled={!info || create.isPending}
        >
          {create.isPending ? t("start.starting") : t("start.start")}
        </button>
      </div>
    </form>
  );
}

/** A protocol's clinical fields, then its research (controller) fields folded away: the
 * start form's layout, shared with the Studies page's arms. */
export function ProtocolFieldGroups({
  clinical,
  research,
  input,
}: {
  clinical: FieldSpec[];
  research: FieldSpec[];
  input: (f: FieldSpec) => ReactElement;
}) {
  const { t } = useTranslation();
  return (
    <>
      <div className="form-grid" data-testid="clinical-fields">
        {clinical.map(input)}
      </div>
      {research.length > 0 && (
        <details className="fold" data-testid="research-fields">
          <summary>{t("start.research", { n: research.length })}</summary>
          <div className="form-grid">{research.map(input)}</div>
        </details>
      )}
    </>
  );
}

export default function StartSessionForm({ patientId }: { patientId: number }) {
  const { t } = useTranslation();
  const protocols = useProtocols();
  const presets = usePresets();
  const sessions = usePatientSessions(patientId);
  const patient = usePatient(patientId);
  const record = patient.data;
  const population: PopulationDraw | null = record?.population_preset
    ? {
        preset: record.population_preset,
        seed: record.population_seed ?? null,
        overrides: (record.population_overrides as Record<string, unknown> | null | undefined) ?? null,
      }
    : null;
  const catalog = protocols.data?.data ?? [];
  const history = [...(sessions.data?.data ?? [])].sort((a, b) => b.id - a.id);
  const [kind, setKind] = useState("");
  const [pacing, setPacing] = useState<Pacing>("live");
  const chosen = kind || history[0]?.kind || "";
  const info = catalog.find((p) => p.kind === chosen) ?? catalog[0];
  const last = history.find((s) => s.kind === info?.kind);
  const stationPresets = presets.data?.data.find((p) => p.kind === info?.kind);
  const ready =
    protocols.isSuccess &&
    (presets.isSuccess || presets.isError) &&
    !sessions.isPending &&
    !patient.isPending;

  return (
    <section className="card" aria-labelledby="start-session-title">
      <h2 id="start-session-title">{t("start.title")}</h2>
      {protocols.isError && (
        <p role="alert" className="error">
          {t("start.loadError", { message: protocols.error.message })}
        </p>
      )}
      <div className="form-grid">
        <div className="field">
          <label htmlFor="session-kind">{t("start.station")}</label>
          <select
            id="session-kind"
            data-testid="session-kind"
            value={info?.kind ?? ""}
            onChange={(e) => setKind(e.target.value)}
            disabled={catalog.length === 0}
          >
            {catalog.map((p) => (
              <option key={p.kind} value={p.kind}>
                {p.title}
              </option>
            ))}
          </select>
        </div>
        <div className="field">
          <label htmlFor="session-pacing">{t("start.pacing")}</label>
          <select
            id="session-pacing"
            data-testid="session-pacing"
            value={pacing}
            onChange={(e) => setPacing(e.target.value === "batch" ? "batch" : "live")}
          >
            <option value="live">{t("start.pacingLive")}</option>
            <option value="batch">{t("start.pacingBatch")}</option>
          </select>
        </div>
      </div>
      {/* Keyed on the kind and the last session so the inputs start from them. */}
      {ready && (
        <ProtocolFields
          key={`${info?.kind ?? "none"}-${last?.id ?? 0}-${population ? "population" : "legacy"}`}
          info={info}
          stationPresets={stationPresets}
          last={last}
          patientId={patientId}
          pacing={pacing}
          population={population}
        />
      )}
    </section>
  );
}
