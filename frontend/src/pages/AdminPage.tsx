import { useState, type FormEvent } from "react";
import { useTranslation } from "react-i18next";
import { useCreateSite, useCreateUser, useSites, useUpdateUser, useUsers } from "../api/clinical";

type Role = "admin" | "therapist" | "researcher";

/** Admins: sites and user accounts. */
export default function AdminPage() {
  const sites = useSites();
  const { t } = useTranslation();
  const users = useUsers();
  const createSite = useCreateSite();
  const createUser = useCreateUser();
  const updateUser = useUpdateUser();
  const [siteCode, setSiteCode] = useState("");
  const [siteName, setSiteName] = useState("");
  const [email, setEmail] = useState("");
  const [password, setPassword] = useState("");
  const [role, setRole] = useState<Role>("therapist");
  const [siteId, setSiteId] = useState<number | "">("");
  const siteList = sites.data?.data ?? [];
  const siteCodeOf = (sid: number) => siteList.find((s) => s.id === sid)?.code ?? String(sid);

  function addSite(e: FormEvent) {
    e.preventDefault();
    createSite.mutate({ code: siteCode, name: siteName }, { onSuccess: () => { setSiteCode(""); setSiteName(""); } });
  }
  function addUser(e: FormEvent) {
    e.preventDefault();
    if (siteId === "") return;
    createUser.mutate(
      { email, password, role, site_id: siteId, granted_site_ids: [] },
      { onSuccess: () => { setEmail(""); setPassword(""); } },
    );
  }
  return (
    <div className="stack">
      <section className="card" aria-labelledby="sites-title">
        <h1 id="sites-title">{t("admin.sites")}</h1>
        <table className="table compact" data-testid="sites-table">
          <thead><tr><th scope="col">{t("admin.code")}</th><th scope="col">{t("admin.name")}</th><th scope="col">{t("admin.timeZone")}</th></tr></thead>
          <tbody>{siteList.map((s) => <tr key={s.id}><td>{s.code}</td><td>{s.name}</td><td>{s.time_zone}</td></tr>)}</tbody>
        </table>
        <form className="row" onSubmit={addSite}>
          <label>{t("admin.code")} <input value={siteCode} required pattern="[A-Za-z0-9._-]+" maxLength={40} onChange={(e) => setSiteCode(e.target.value)} data-testid="site-code" /></label>
          <label>{t("admin.name")} <input value={siteName} required maxLength={200} onChange={(e) => setSiteName(e.target.value)} data-testid="site-name" /></label>
          <button type="submit" disabled={createSite.isPending} data-testid="site-create">{t("admin.addSite")}</button>
          {createSite.error && <span role="alert" className="error">{createSite.error.message}</span>}
        </form>
      </section>
      <section className="card" aria-labelledby="users-title">
        <h2 id="users-title">{t("admin.users")}</h2>
        <table className="table compact" data-testid="users-table">
          <thead><tr><th scope="col">{t("admin.email")}</th><th scope="col">{t("admin.role")}</th><th scope="col">{t("admin.site")}</th><th scope="col">{t("admin.grants")}</th><th scope="col">{t("admin.active")}</th></tr></thead>
          <tbody>
            {(users.data?.data ?? []).map((u) => (
              <tr key={u.id}>
                <td>{u.email}</td>
                <td>{t(`common.role.${u.role}`)}</td>
                <td>{siteCodeOf(u.site_id)}</td>
                <td>{u.granted_site_ids.map(siteCodeOf).join(", ") || "—"}</td>
                <td>
                  <label>
                    <input
                      type="checkbox"
                      checked={u.is_active}
                      onChange={(e) => updateUser.mutate({ userId: u.id, body: { is_active: e.target.checked } })}
                    />{" "}
                    {u.is_active ? t("admin.isActive") : t("admin.inactive")}
                  </label>
                </td>
              </tr>
            ))}
          </tbody>
        </table>
        <form className="row" onSubmit={addUser}>
          <label>{t("admin.email")} <input type="email" value={email} required onChange={(e) => setEmail(e.target.value)} data-testid="user-new-email" /></label>
          <label>{t("login.password")} <input type="password" value={password} required minLength={8} onChange={(e) => setPassword(e.target.value)} data-testid="user-new-password" /></label>
          <label>
            {t("admin.role")}
            <select value={role} onChange={(e) => setRole(e.target.value as Role)} data-testid="user-new-role">
              <option value="therapist">{t("common.role.therapist")}</option><option value="researcher">{t("common.role.researcher")}</option><option value="admin">{t("common.role.admin")}</option>
            </select>
          </label>
          <label>
            {t("admin.site")}
            <select value={siteId} required onChange={(e) => setSiteId(e.target.value ? Number(e.target.value) : "")} data-testid="user-new-site">
              <option value="">{t("admin.choose")}</option>
              {siteList.map((s) => <option key={s.id} value={s.id}>{s.code}</option>)}
            </select>
          </label>
          <button type="submit" disabled={createUser.isPending} data-testid="user-create">{t("admin.addUser")}</button>
          {createUser.error && <span role="alert" className="error">{createUser.error.message}</span>}
        </form>
      </section>
    </div>
  );
}
