// Turns a pydantic JSON schema (ProtocolInfo.json_schema) into form field specs.

export type FieldKind = "number" | "integer" | "enum" | "boolean" | "string" | "json" | "list";

export interface FieldSpec {
  name: string;
  label: string;
  kind: FieldKind;
  description?: string;
  minimum?: number;
  maximum?: number;
  options?: string[];
  required: boolean;
  nullable: boolean;
  /** kind "list": the fields of one item (an array of objects, e.g. planar tasks) */
  items?: FieldSpec[];
  /** kind "list": each item's defaults */
  itemDefaults?: Record<string, unknown>;
  /** the schema's `group` mark: "simulation" = the virtual patient's own parameter
   * (impairment, spasticity, tone), not a therapist's choice */
  group?: string;
}

/** A field the virtual patient owns: a population patient's draw sets it, not the form. */
export const isSimulationField = (f: FieldSpec): boolean => f.group === "simulation";

type Json = Record<string, unknown>;

const isObj = (v: unknown): v is Json => v !== null && typeof v === "object" && !Array.isArray(v);

function resolve(node: Json, root: Json, depth = 0): Json {
  if (depth > 8) return node;
  const ref = node["$ref"];
  if (typeof ref === "string" && ref.startsWith("#/")) {
    let target: unknown = root;
    for (const part of ref.slice(2).split("/")) target = isObj(target) ? target[part] : undefined;
    if (isObj(target)) return { ...resolve(target, root, depth + 1), ...withoutRef(node) };
  }
  const allOf = node["allOf"];
  if (Array.isArray(allOf) && allOf.length === 1 && isObj(allOf[0])) {
    return { ...resolve(allOf[0], root, depth + 1), ...withoutKey(node, "allOf") };
  }
  return node;
}

const withoutRef = (n: Json) => withoutKey(n, "$ref");
function withoutKey(n: Json, key: string): Json {
  const copy = { ...n };
  delete copy[key];
  return copy;
}

const num = (v: unknown): number | undefined =>
  typeof v === "number" && Number.isFinite(v) ? v : undefined;

function humanize(name: string): string {
  const s = name.replace(/_/g, " ");
  return s.charAt(0).toUpperCase() + s.slice(1);
}

export function fieldsFromSchema(schema: Json, root: Json = schema): FieldSpec[] {
  const props = schema["properties"];
  if (!isObj(props)) return [];
  const required = new Set(Array.isArray(schema["required"]) ? (schema["required"] as unknown[]) : []);
  const out: FieldSpec[] = [];
  for (const [name, raw] of Object.entries(props)) {
    if (!isObj(raw)) continue;
    let node = resolve(raw, root);
    if (node["readOnly"] === true) continue; // fixed by the station kind: not a choice
    let nullable = false;
    const anyOf = node["anyOf"] ?? node["oneOf"];
    if (Array.isArray(anyOf)) {
      const branches = anyOf.filter(isObj).map((b) => resolve(b, root));
      const nonNull = branches.filter((b) => b["type"] !== "null");
      nullable = nonNull.length < branches.length;
      if (nonNull.length === 1 && nonNull[0]) node = { ...nonNull[0], ...withoutKey(node, anyOf === node["anyOf"] ? "anyOf" : "oneOf") };
    }
    const type = Array.isArray(node["type"])
      ? (node["type"] as unknown[]).find((t) => t !== "null")
      : node["type"];
    if (Array.isArray(node["type"]) && (node["type"] as unknown[]).includes("null")) nullable = true;
    let kind: FieldKind;
    let options: string[] | undefined;
    if (Array.isArray(node["enum"])) {
      kind = "enum";
      options = (node["enum"] as unknown[]).map(String);
    } else if (node["const"] !== undefined) {
      kind = "enum";
      options = [String(node["const"])];
    } else if (type === "integer") kind = "integer";
    else if (type === "number") kind = "number";
    else if (type === "boolean") kind = "boolean";
    else if (type === "string") kind = "string";
    else kind = "json";
    let items: FieldSpec[] | undefined;
    let itemDefaults: Record<string, unknown> | undefined;
    if (type === "array" && isObj(node["items"])) {
      const item = resolve(node["items"], root);
      if (isObj(item["properties"])) {
        kind = "list";
        items = fieldsFromSchema(item, root);
        itemDefaults = {};
        for (const [k, v] of Object.entries(item["properties"] as Json)) {
          if (isObj(v) && v["default"] !== undefined) itemDefaults[k] = v["default"];
        }
      }
    }
    out.push({
      name,
      label: typeof node["title"] === "string" ? node["title"] : humanize(name),
      kind,
      description: typeof node["description"] === "string" ? node["description"] : undefined,
      minimum: num(node["minimum"]) ?? num(node["exclusiveMinimum"]),
      maximum: num(node["maximum"]) ?? num(node["exclusiveMaximum"]),
      options,
      required: required.has(name),
      nullable,
      items,
      itemDefaults,
      group: typeof node["group"] === "string" ? node["group"] : undefined,
    });
  }
  return out;
}

/** Form state is kept as strings (checkbox: "true"/"false"). */
export function initialValue(field: FieldSpec, value: unknown): string {
  if (value === undefined || value === null) return field.kind === "boolean" ? "false" : "";
  if (field.kind === "json" || field.kind === "list") return JSON.stringify(value);
  return String(value);
}

export interface ParsedValues {
  values: Record<string, unknown>;
  errors: Record<string, string>;
}

export function parseValues(fields: FieldSpec[], raw: Record<string, string>): ParsedValues {
  const values: Record<string, unknown> = {};
  const errors: Record<string, string> = {};
  for (const f of fields) {
    const text = (raw[f.name] ?? "").trim();
    if (text === "" && f.kind !== "boolean") {
      if (f.nullable) values[f.name] = null;
      else if (f.required) errors[f.name] = "required";
      continue; // omitted: the backend applies its default
    }
    switch (f.kind) {
      case "integer":
      case "number": {
        const n = Number(text);
        if (!Number.isFinite(n) || (f.kind === "integer" && !Number.isInteger(n))) {
          errors[f.name] = f.kind === "integer" ? "must be a whole number" : "must be a number";
        } else values[f.name] = n;
        break;
      }
      case "boolean":
        values[f.name] = text === "true";
        break;
      case "json":
      case "list":
        try {
          values[f.name] = JSON.parse(text);
        } catch {
          errors[f.name] = "must be valid JSON";
        }
        break;
      default:
        values[f.name] = text;
    }
  }
  return { values, errors };
}
