import { useState } from "react";
import { useTranslation } from "react-i18next";
import { useAudit, type AuditFilters } from "../api/clinical";
import { fmtUtc } from "../format";

const ACTIONS = ["", "create", "update", "archive", "login", "login_failed", "logout", "export", "session_control", "permission_denied"];

/** A datetime-local value read as UTC, as the table shows times ("" -> no bound). */
function utcIso(value: string): string | undefined {
  return value ? new Date(`${value}Z`).toISOString() : undefined;
}

/** An audit event's old or new values: one "key value" item per field, wrapping in the
 * column (nested values as JSON). */
function Change({ value }: { value: Record<string, unknown> | null | undefined }) {
  if (!value) return null;
  return (
    <code>
      {Object.entries(value).map(([k, v]) => (
        <span className="kv" key={k}>
          <b>{k}</b> {typeof v === "object" && v !== null ? JSON.stringify(v) : String(v)}
        </span>
      ))}
    </code>
  );
}

/** Admins: the audit trail, filtered and paginated (newest first). */
export default function AuditPage() {
  const [filters, setFilters] = useState<AuditFilters>({ offset: 0 });
  const audit = useAudit(filters);
  const { t } = useTranslation();
  const set = (patch: Partial<AuditFilters>) => setFilters((f) => ({ ...f, ...patch, offset: 0 }));
  const count = audit.data?.count ?? 0;
  return (
    <section className="card stack">
      <h1>{t("audit.title")}</h1>
      <div className="row">
        <label>{t("audit.action")}
          <select value={filters.action ?? ""} onChange={(e) => set({ action: e.target.value || undefined })} data-testid="audit-action">
            {ACTIONS.map((a) => <option key={a} value={a}>{a || t("audit.any")}</option>)}
          </select>
        </label>
        <label>{t("audit.objectType")} <input value={filters.object_type ?? ""} onChange={(e) => set({ object_type: e.target.value || undefined })} data-testid="audit-object-type" /></label>
        <label>{t("audit.objectId")} <input value={filters.object_id ?? ""} onChange={(e) => set({ object_id: e.target.value || undefined })} data-testid="audit-object-id" /></label>
        <label>{t("audit.userId")} <input inputMode="numeric" value={filters.user_id ?? ""} onChange={(e) => set({ user_id: Number(e.target.value) || undefined })} /></label>
        <label>{t("audit.since")} <input type="datetime-local" onChange={(e) => set({ since: utcIso(e.target.value) })} data-testid="audit-since" /></label>
        <label>{t("audit.until")} <input type="datetime-local" onChange={(e) => set({ until: utcIso(e.target.value) })} data-testid="audit-until" /></label>
      </div>
      {audit.isError && <p role="alert" className="error">{audit.error.message}</p>}
      <div className="scroll-x">
      <table className="table compact audit" data-testid="audit-table">
        <thead><tr><th scope="col">#</th><th scope="col">{t("audit.when")}</th><th scope="col">{t("audit.who")}</th><th scope="col">{t("audit.action")}</th><th scope="col">{t("audit.object")}</th><th scope="col">{t("audit.old")}</th><th scope="col">{t("audit.new")}</th><th scope="col">{t("audit.detail")}</th></tr></thead>
        <tbody>
          {(audit.data?.data ?? []).map((r) => (
            <tr key={r.id}>
              <td>{r.seq}</td>
              <td>{fmtUtc(r.at)}</td>
              <td>{r.user_email ?? "—"}</td>
              <td>{r.action}</td>
              <td>{r.object_type} {r.object_id}</td>
              <td className="json"><Change value={r.old} /></td>
              <td className="json"><Change value={r.new} /></td>
              <td>{r.detail}</td>
            </tr>
          ))}
        </tbody>
      </table>
      </div>
      <p>
        {t("audit.rows", { count })}{" "}
        <button type="button" disabled={filters.offset === 0} onClick={() => setFilters((f) => ({ ...f, offset: Math.max(0, f.offset - 50) }))}>{t("audit.newer")}</button>{" "}
        <button type="button" disabled={filters.offset + 50 >= count} onClick={() => setFilters((f) => ({ ...f, offset: f.offset + 50 }))}>{t("audit.older")}</button>
      </p>
    </section>
  );
}
