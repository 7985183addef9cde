import { useTranslation } from "react-i18next";
import { Link, NavLink, Outlet } from "react-router-dom";
import { useLogout, useMe } from "../api/queries";

function TopBar({ email, role }: { email: string; role: string }) {
  const logout = useLogout();
  const { t } = useTranslation();
  return (
    <header className="topbar">
      <Link to="/patients" className="brand">
        {t("app.name")}
      </Link>
      <nav aria-label={t("nav.main")}>
        <NavLink to="/patients">{t("nav.patients")}</NavLink>
        {role === "admin" && <NavLink to="/admin" data-testid="nav-admin">{t("nav.admin")}</NavLink>}
        {role === "admin" && <NavLink to="/audit" data-testid="nav-audit">{t("nav.audit")}</NavLink>}
        {(role === "researcher" || role === "admin") && <NavLink to="/studies" data-testid="nav-studies">{t("nav.studies")}</NavLink>}
      </nav>
      <div className="user" aria-label={t("nav.user")}>
        <span data-testid="user-email">{email}</span>
        <span className="role" data-testid="user-role">
          {t(`common.role.${role}`, { defaultValue: role })}
        </span>
        <button
          type="button"
          data-testid="logout"
          disabled={logout.isPending}
          onClick={() => logout.mutate()}
        >
          {t("nav.logout")}
        </button>
      </div>
    </header>
  );
}

/** Authenticated shell: loads the current user, then shows the top bar and page. */
export default function Layout() {
  const me = useMe();
  const { t } = useTranslation();
  if (me.isPending) {
    return <p className="page-status">{t("common.loading")}</p>;
  }
  if (me.isError) {
    // The API client already redirects to /login on 401; this covers other failures.
    return (
      <main className="page">
        <p role="alert" className="error">
          {t("nav.accountError", { message: me.error.message })}
        </p>
        <Link to="/login">{t("login.signIn")}</Link>
      </main>
    );
  }
  return (
    <>
      <TopBar email={me.data.email} role={me.data.role} />
      <main className="page">
        <Outlet />
      </main>
    </>
  );
}
