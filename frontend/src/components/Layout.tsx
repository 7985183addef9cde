import { Link, NavLink, Outlet } from "react-router-dom";
import { useLogout, useMe } from "../api/queries";

function TopBar({ email, role }: { email: string; role: string }) {
  const logout = useLogout();
  return (
    <header className="topbar">
      <Link to="/patients" className="brand">
        Rehab station
      </Link>
      <nav aria-label="Main">
        <NavLink to="/patients">Patients</NavLink>
        {role === "admin" && <NavLink to="/admin" data-testid="nav-admin">Users &amp; sites</NavLink>}
        {role === "admin" && <NavLink to="/audit" data-testid="nav-audit">Audit</NavLink>}
        {(role === "researcher" || role === "admin") && <NavLink to="/studies" data-testid="nav-studies">Studies</NavLink>}
      </nav>
      <div className="user" aria-label="Signed-in user">
        <span data-testid="user-email">{email}</span>
        <span className="role" data-testid="user-role">
          {role}
        </span>
        <button
          type="button"
          data-testid="logout"
          disabled={logout.isPending}
          onClick={() => logout.mutate()}
        >
          Logout
        </button>
      </div>
    </header>
  );
}

/** Authenticated shell: loads the current user, then shows the top bar and page. */
export default function Layout() {
  const me = useMe();
  if (me.isPending) {
    return <p className="page-status">Loading…</p>;
  }
  if (me.isError) {
    // The API client already redirects to /login on 401; this covers other failures.
    return (
      <main className="page">
        <p role="alert" className="error">
          Could not load your account: {me.error.message}
        </p>
        <Link to="/login">Sign in</Link>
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
