// The single place that talks HTTP to the backend. Components never import this
// directly; they use the hooks in ./queries.ts.
import createClient, { type Middleware } from "openapi-fetch";
import i18n from "../i18n";
import type { components, paths } from "./schema";

export type Schemas = components["schemas"];
export type UserRead = Schemas["UserRead"];
export type LoginRequest = Schemas["LoginRequest"];
export type LoginResponse = Schemas["LoginResponse"];
export type PatientRead = Schemas["PatientRead"];
export type PatientList = Schemas["PatientList"];
export type PatientCreate = Schemas["PatientCreate"];
export type SessionRead = Schemas["SessionRead"];
/** The session after a control command, with the acknowledgement (e-stop read-back). */
export type SessionControlRead = Schemas["SessionControlRead"];
export type SessionList = Schemas["SessionList"];
export type SessionCreate = Schemas["SessionCreate"];
export type SessionStatus = SessionRead["status"];
export type Pacing = SessionCreate["pacing"];
export type ProtocolInfo = Schemas["ProtocolInfo"];
export type ProtocolCatalog = Schemas["ProtocolCatalog"];
export type TrialRead = Schemas["TrialRead"];
export type TrialList = Schemas["TrialList"];
export type UnassistedSession = Schemas["UnassistedSession"];
export type UnassistedList = Schemas["UnassistedList"];
export type EventRead = Schemas["EventRead"];
export type EventList = Schemas["EventList"];
export type ControlRequest = Schemas["ControlRequest"];
export type ControlCommand = ControlRequest["command"];
export type PresetCatalog = Schemas["PresetCatalog"];
export type StationPresets = Schemas["StationPresets"];
export type DisplayTokenRead = Schemas["DisplayTokenRead"];
export type DisplayState = Schemas["DisplayState"];

export const CSRF_COOKIE = "rehab_csrf";
const UNSAFE_METHODS = new Set(["POST", "PUT", "PATCH", "DELETE"]);

export function readCookie(name: string): string | null {
  for (const part of document.cookie.split(";")) {
    const eq = part.indexOf("=");
    if (eq < 0) continue;
    if (part.slice(0, eq).trim() === name) {
      return decodeURIComponent(part.slice(eq + 1).trim());
    }
  }
  return null;
}

/** Send the user to the login page, remembering where they were. */
export function redirectToLogin(): void {
  const here = window.location.pathname + window.location.search;
  if (window.location.pathname === "/login") return;
  window.location.assign(`/login?next=${encodeURIComponent(here)}`);
}

const authMiddleware: Middleware = {
  onRequest({ request }) {
    if (UNSAFE_METHODS.has(request.method.toUpperCase())) {
      const token = readCookie(CSRF_COOKIE);
      if (token) request.headers.set("X-CSRF-Token", token);
    }
    return request;
  },
  onResponse({ request, response }) {
    // A failed login is a 401 too; the login form shows that one itself.
    const isLogin = new URL(request.url, window.location.origin).pathname === "/api/auth/login";
    if (response.status === 401 && !isLogin) redirectToLogin();
    return response;
  },
};

export const client = createClient<paths>({ baseUrl: "", credentials: "same-origin" });
client.use(authMiddleware);

/**
 * Error thrown by every API helper. The API answers every 4xx/5xx with an RFC 9457
 * problem document (`application/problem+json`: `type`, `title`, `status`, `detail`,
 * and for a 422 `errors`, the invalid fields). `messages` are the human-readable lines:
 * one per invalid field for a 422, else the `detail` string.
 */
export class ApiError extends Error {
  readonly status: number;
  readonly messages: string[];
  /** Field name -> messages, for 422 validation errors (last `loc` element). */
  readonly fieldErrors: Record<string, string[]>;
  /** The problem `type` URI (absent when the body was not a problem document). */
  readonly type: string | undefined;
  /** The problem `title` (same for every problem of one `type`). */
  readonly title: string | undefined;

  constructor(status: number, body: unknown) {
    const { messages, fieldErrors, type, title } = parseProblem(status, body);
    super(messages.join("; "));
    this.name = "ApiError";
    this.status = status;
    this.messages = messages;
    this.fieldErrors = fieldErrors;
    this.type = type;
    this.title = title;
  }
}

interface ParsedProblem {
  messages: string[];
  fieldErrors: Record<string, string[]>;
  type?: string;
  title?: string;
}

/** `loc: msg` lines and field -> messages of a 422's invalid fields. */
function parseInvalidFields(
  items: unknown[],
): { messages: string[]; fieldErrors: Record<string, string[]> } {
  const messages: string[] = [];
  const fieldErrors: Record<string, string[]> = {};
  for (const item of items) {
    if (item === null || typeof item !== "object") continue;
    const loc = Array.isArray((item as { loc?: unknown }).loc)
      ? ((item as { loc: unknown[] }).loc.filter((p) => p !== "body") as (string | number)[])
      : [];
    const msg = String((item as { msg?: unknown }).msg ?? i18n.t("errors.invalidValue"));
    const field = loc.length ? String(loc[loc.length - 1]) : "";
    messages.push(field ? `${loc.join(".")}: ${msg}` : msg);
    if (field) (fieldErrors[field] ??= []).push(msg);
  }
  return { messages, fieldErrors };
}

function parseProblem(status: number, body: unknown): ParsedProblem {
  const doc =
    body !== null && typeof body === "object" ? (body as Record<string, unknown>) : undefined;
  const rawType = doc?.type;
  const rawTitle = doc?.title;
  const type = typeof rawType === "string" ? rawType : undefined;
  const title = typeof rawTitle === "string" ? rawTitle : undefined;
  // A 422 names its invalid fields in `errors`; before problem documents the list was
  // `detail` itself, which is still understood.
  const errors = doc?.errors;
  const detail = doc?.detail;
  const fields = Array.isArray(errors) ? errors : Array.isArray(detail) ? detail : undefined;
  if (fields) {
    const parsed = parseInvalidFields(fields);
    if (parsed.messages.length) return { ...parsed, type, title };
  }
  if (typeof detail === "string" && detail) {
    return { messages: [detail], fieldErrors: {}, type, title };
  }
  if (title) return { messages: [title], fieldErrors: {}, type, title };
  return { messages: [i18n.t("errors.requestFailed", { status })], fieldErrors: {}, type, title };
}

interface FetchResult<T> {
  data?: T;
  error?: unknown;
  response: Response;
}

/** The data of an openapi-fetch result, or an ApiError (the one place that decides). */
export function unwrap<T>(result: FetchResult<T>): T {
  if (!result.response.ok || result.error !== undefined) {
    throw new ApiError(result.response.status, result.error);
  }
  return result.data as T;
}

export const api = {
  async login(body: LoginRequest): Promise<LoginResponse> {
    return unwrap(await client.POST("/api/auth/login", { body }));
  },
  async logout(): Promise<void> {
    const { response } = await client.POST("/api/auth/logout");
    if (!response.ok && response.status !== 401) throw new ApiError(response.status, undefined);
  },
  async me(): Promise<UserRead> {
    return unwrap(await client.GET("/api/auth/me"));
  },
  async listPatients(q: string, offset: number, limit = 50): Promise<PatientList> {
    return unwrap(
      await client.GET("/api/patients", {
        params: { query: q ? { q, limit, offset } : { limit, offset } },
      }),
    );
  },
  async createPatient(body: PatientCreate): Promise<PatientRead> {
    return unwrap(await client.POST("/api/patients", { body }));
  },
  async getPatient(id: number): Promise<PatientRead> {
    return unwrap(
      await client.GET("/api/patients/{patient_id}", { params: { path: { patient_id: id } } }),
    );
  },
  async patientSessions(id: number): Promise<SessionList> {
    return unwrap(
      await client.GET("/api/patients/{patient_id}/sessions", {
        params: { path: { patient_id: id } },
      }),
    );
  },
  async patientUnassisted(id: number): Promise<UnassistedList> {
    return unwrap(
      await client.GET("/api/patients/{patient_id}/unassisted-tracking", {
        params: { path: { patient_id: id } },
      }),
    );
  },
  async protocols(): Promise<ProtocolCatalog> {
    return unwrap(await client.GET("/api/protocols"));
  },
  async sites(): Promise<Schemas["SiteList"]> {
    return unwrap(await client.GET("/api/sites"));
  },
  async presets(): Promise<PresetCatalog> {
    return unwrap(await client.GET("/api/presets"));
  },
  async displayToken(id: number): Promise<DisplayTokenRead> {
    return unwrap(
      await client.POST("/api/sessions/{session_id}/display-token", {
        params: { path: { session_id: id } },
      }),
    );
  },
  /** The patient display's state: the display token, not a login (no redirect on 401). */
  async display(id: number, token: string): Promise<DisplayState> {
    const response = await fetch(
      `/api/display/${encodeURIComponent(String(id))}?token=${encodeURIComponent(token)}`,
      { credentials: "omit" },
    );
    const body: unknown = await response.json().catch(() => undefined);
    if (!response.ok) throw new ApiError(response.status, body);
    return body as DisplayState;
  },
  async createSession(body: SessionCreate): Promise<SessionRead> {
    return unwrap(await client.POST("/api/sessions", { body }));
  },
  async getSession(id: number): Promise<SessionRead> {
    return unwrap(
      await client.GET("/api/sessions/{session_id}", { params: { path: { session_id: id } } }),
    );
  },
  async sessionTrials(id: number): Promise<TrialList> {
    return unwrap(
      await client.GET("/api/sessions/{session_id}/trials", {
        params: { path: { session_id: id } },
      }),
    );
  },
  async sessionEvents(id: number): Promise<EventList> {
    return unwrap(
      await client.GET("/api/sessions/{session_id}/events", {
        params: { path: { session_id: id } },
      }),
    );
  },
  /**
   * Pause, resume, stop, reset or e-stop a session. An e-stop goes to the control
   * gateway first (a process of its own that dashboard reads cannot slow), and to the
   * API's own route when the gateway does not answer or refuses: an e-stop is never
   * lost to the gateway being down or misconfigured.
   */
  async control(id: number, command: ControlCommand): Promise<SessionControlRead> {
    const body: ControlRequest = { command };
    if (command === "estop") {
      const viaGateway = await estopViaGateway(id, body);
      if (viaGateway !== null) return viaGateway;
    }
    return unwrap(
      await client.POST("/api/sessions/{session_id}/control", {
        params: { path: { session_id: id } },
        body,
      }),
    );
  },
};

let gatewayUrl: Promise<string | null> | null = null;

/** The control gateway's address (asked once per page load), or null when there is none. */
export function controlGateway(): Promise<string | null> {
  gatewayUrl ??= client
    .GET("/api/control-gateway")
    .then((r) => r.data?.url ?? null)
    .catch(() => null);
  return gatewayUrl;
}

/** The e-stop through the gateway; null when it did not answer 2xx (use the API route). */
async function estopViaGateway(
  id: number,
  body: ControlRequest,
): Promise<SessionControlRead | null> {
  const base = await controlGateway();
  if (base === null) return null;
  const headers: Record<string, string> = { "Content-Type": "application/json" };
  const csrf = readCookie(CSRF_COOKIE);
  if (csrf) headers["X-CSRF-Token"] = csrf;
  try {
    const response = await fetch(
      `${base}/api/sessions/${encodeURIComponent(String(id))}/control`,
      { method: "POST", credentials: "include", headers, body: JSON.stringify(body) },
    );
    if (!response.ok) return null;
    return (await response.json()) as SessionControlRead;
  } catch {
    return null; // not reachable (down, blocked, CORS): the API's route answers
  }
}

/** ws:// or wss:// URL of a session's live stream on this origin. */
export function liveSocketUrl(sessionId: number): string {
  const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${window.location.host}/api/sessions/${encodeURIComponent(String(sessionId))}/live`;
}
