/** Date and time in `timeZone` (the site's), with the zone's name shown. */
export function fmtDateTime(value: string | null | undefined, timeZone?: string): string {
  if (!value) return "—";
  const d = new Date(value);
  if (Number.isNaN(d.getTime())) return value;
  try {
    return d.toLocaleString("en-GB", { timeZone, timeZoneName: "short" });
  } catch {
    return d.toLocaleString("en-GB", { timeZoneName: "short" });
  }
}

/** "2026-12-12 09:31:35 UTC": for records read across time zones (the audit trail). */
export function fmtUtc(value: string | null | undefined): string {
  if (!value) return "—";
  const d = new Date(value);
  return Number.isNaN(d.getTime()) ? value : `${d.toISOString().slice(0, 19).replace("T", " ")} UTC`;
}

export function fmtTime(value: string | null | undefined, timeZone?: string): string {
  if (!value) return "—";
  const d = new Date(value);
  if (Number.isNaN(d.getTime())) return value;
  try {
    return d.toLocaleTimeString("en-GB", { timeZone, timeZoneName: "short" });
  } catch {
    return d.toLocaleTimeString("en-GB", { timeZoneName: "short" });
  }
}

export function fmtNum(value: number | null | undefined, digits = 3): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "—";
  return value.toFixed(digits);
}

/** Route param -> positive integer id, or NaN. */
export function parseId(raw: string | undefined): number {
  if (!raw || !/^\d+$/.test(raw)) return Number.NaN;
  return Number(raw);
}

/** The short name clinicians use for an assessment instrument ("fmaue" -> "FMA-UE"). */
export function instrumentName(instrument: string): string {
  return instrument === "fmaue" ? "FMA-UE" : instrument.toUpperCase();
}
