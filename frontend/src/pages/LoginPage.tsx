import { useState, type FormEvent } from "react";
import { useTranslation } from "react-i18next";
import { useNavigate, useSearchParams } from "react-router-dom";
import { useLogin } from "../api/queries";

function safeNext(next: string | null): string {
  // Only same-site paths; never "//host" or absolute URLs.
  if (next && next.startsWith("/") && !next.startsWith("//") && !next.startsWith("/login")) {
    return next;
  }
  return "/patients";
}

export default function LoginPage() {
  const [email, setEmail] = useState("");
  const [password, setPassword] = useState("");
  const login = useLogin();
  const navigate = useNavigate();
  const [params] = useSearchParams();
  const { t } = useTranslation();

  const onSubmit = (e: FormEvent) => {
    e.preventDefault();
    login.mutate(
      { email: email.trim(), password },
      { onSuccess: () => navigate(safeNext(params.get("next")), { replace: true }) },
    );
  };

  const error = login.error;
  const message = !error
    ? null
    : error.status === 401
      ? t("login.wrong")
      : error.message;

  return (
    <main className="login-page">
      <form className="card login-card" onSubmit={onSubmit} aria-labelledby="login-title">
        <h1 id="login-title">{t("app.name")}</h1>
        <p className="muted">{t("login.intro")}</p>
        <label htmlFor="login-email">{t("login.email")}</label>
        <input
          id="login-email"
          data-testid="login-email"
          type="text"
          inputMode="email"
          autoComplete="username"
          required
          value={email}
          onChange={(e) => setEmail(e.target.value)}
        />
        <label htmlFor="login-password">{t("login.password")}</label>
        <input
          id="login-password"
          data-testid="login-password"
          type="password"
          autoComplete="current-password"
          required
          value={password}
          onChange={(e) => setPassword(e.target.value)}
        />
        {message && (
          <p role="alert" className="error" data-testid="login-error">
            {message}
          </p>
        )}
        <button
          type="submit"
          className="primary"
          data-testid="login-submit"
          disabled={login.isPending}
        >
          {login.isPending ? t("login.signingIn") : t("login.signIn")}
        </button>
      </form>
    </main>
  );
}
