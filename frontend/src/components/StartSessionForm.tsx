import { useMemo, useState, type FormEvent } from "react";
import { useNavigate } from "react-router-dom";
import type { Pacing, ProtocolInfo } from "../api/client";
import { useCreateSession, useProtocols } from "../api/queries";
import { fieldsFromSchema, initialValue, parseValues, type FieldSpec } from "../protocolSchema";
import { ErrorMessages } from "./ErrorMessages";

function defaultsFor(info: ProtocolInfo | undefined, fields: FieldSpec[]): Record<string, string> {
  const out: Record<string, string> = {};
  const props = (info?.json_schema["properties"] ?? {}) as Record<string, { default?: unknown }>;
  for (const f of fields) {
    const v = info?.defaults[f.name] !== undefined ? info.defaults[f.name] : props[f.name]?.default;
    out[f.name] = initialValue(f, v);
  }
  return out;
}

function ProtocolInput({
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
  const id = `protocol-${field.name}`;
  const descId = field.description || error ? `${id}-desc` : undefined;
  const common = { id, "data-testid": id, name: field.name, "aria-describedby": descId };
  let input;
  if (field.kind === "enum") {
    input = (
      <select {...common} value={value} onChange={(e) => onChange(e.target.value)}>
        {field.nullable && <option value="">(none)</option>}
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
    input = (
      <input {...common} type="text" value={value} onChange={(e) => onChange(e.target.value)} />
    );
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

function ProtocolFields({
  info,
  patientId,
  pacing,
}: {
  info: ProtocolInfo | undefined;
  patientId: number;
  pacing: Pacing;
}) {
  const fields = useMemo(() => (info ? fieldsFromSchema(info.json_schema) : []), [info]);
  const [values, setValues] = useState<Record<string, string>>(() => defaultsFor(info, fields));
  const [localErrors, setLocalErrors] = useState<Record<string, string>>({});
  const create = useCreateSession();
  const navigate = useNavigate();
  const serverErrors = create.error?.fieldErrors ?? {};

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

  return (
    <form onSubmit={onSubmit} aria-label="Protocol parameters" noValidate>
      <div className="form-grid">
        {fields.map((f) => (
          <ProtocolInput
            key={f.name}
            field={f}
            value={values[f.name] ?? ""}
            error={localErrors[f.name] ?? serverErrors[f.name]?.join("; ")}
            onChange={(v) => setValues((old) => ({ ...old, [f.name]: v }))}
          />
        ))}
      </div>
      <ErrorMessages error={create.error} testId="session-start-error" />
      <div className="actions">
        <button
          type="button"
          onClick={() => {
            setValues(defaultsFor(info, fields));
            setLocalErrors({});
          }}
        >
          Restore defaults
        </button>
        <button
          type="submit"
          className="primary"
          data-testid="session-start"
          disabled={!info || create.isPending}
        >
          {create.isPending ? "Starting…" : "Start session"}
        </button>
      </div>
    </form>
  );
}

export default function StartSessionForm({ patientId }: { patientId: number }) {
  const protocols = useProtocols();
  const catalog = protocols.data?.data ?? [];
  const [kind, setKind] = useState("");
  const [pacing, setPacing] = useState<Pacing>("live");
  const info = catalog.find((p) => p.kind === kind) ?? catalog[0];

  return (
    <section className="card" aria-labelledby="start-session-title">
      <h2 id="start-session-title">Start a session</h2>
      {protocols.isError && (
        <p role="alert" className="error">
          Could not load protocols: {protocols.error.message}
        </p>
      )}
      <div className="form-grid">
        <div className="field">
          <label htmlFor="session-kind">Protocol</label>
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
          <label htmlFor="session-pacing">Pacing</label>
          <select
            id="session-pacing"
            data-testid="session-pacing"
            value={pacing}
            onChange={(e) => setPacing(e.target.value === "batch" ? "batch" : "live")}
          >
            <option value="live">live (real time)</option>
            <option value="batch">batch (as fast as possible)</option>
          </select>
        </div>
      </div>
      {/* Keyed on the kind so the inputs reset to that protocol's defaults. */}
      <ProtocolFields key={info?.kind ?? "none"} info={info} patientId={patientId} pacing={pacing} />
    </section>
  );
}
