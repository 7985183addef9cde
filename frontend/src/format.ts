const DATE_TIME = {
  year: "numeric",
  month: "2-digit",
  day: "2-digit",
  hour: "2-digit",
  minute: "2-digit",
  second: "2-digit",
  hourCycle: "h23",
  timeZoneName: "short",
} as const;

/** "16/12/2026, 01:55:32 GMT+13": date and time in `timeZone` (the site's; the
 * browser's when unknown), with the zone's name shown. */
export function fmtDateTime(value: string | null | undefined, timeZone?: string): string {
  if (!value) return "—";
  const d = new Date(value);
  if (Number.isNaN(d.getTime())) return value;
  try {
    return d.toLocaleString("en-GB", { ...DATE_TIME, timeZone });
  } catch {
    return d.toLocaleString("en-GB", DATE_TIME);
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
    return d.toLocaleTimeString("en-GB", { hourCycle: "h23", timeZone, timeZoneName: "short" });
  } catch {
    return d.toLocaleTimeString("en-GB", { hourCycle: "h23", timeZoneName: "short" });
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

/** The calendar day ("2026-12-15") of `value` in `timeZone` (the site's). */
export function dayIn(value: string, timeZone?: string): string {
  const d = new Date(value);
  const opts = { year: "numeric", month: "2-digit", day: "2-digit" } as const;
  try {
    return d.toLocaleDateString("en-CA", { ...opts, timeZone });
  } catch {
    return d.toLocaleDateString("en-CA", opts);
  }
}

/** The Monday ("2026-12-14") of the week `value` falls in, in `timeZone`. */
export function weekOf(value: string, timeZone?: string): string {
  const day = new Date(`${dayIn(value, timeZone)}T00:00:00Z`);
  day.setUTCDate(day.getUTCDate() - ((day.getUTCDay() + 6) % 7));
  return day.toISOString().slice(0, 10);
}

/** The time zone a page's times are shown in: the site's, else the browser's. */
export function zoneName(timeZone?: string): string {
  return timeZone ?? Intl.DateTimeFormat().resolvedOptions().timeZone;
}
