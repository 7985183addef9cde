// TanStack Query hooks: the only API surface the components use.
import { useEffect, useRef, useState } from "react";
import {
  keepPreviousData,
  useMutation,
  useQueries,
  useQuery,
  useQueryClient,
  type QueryClient,
} from "@tanstack/react-query";
import {
  ApiError,
  api,
  client,
  controlGateway,
  liveSocketUrl,
  type ControlCommand,
  type LoginRequest,
  type PatientCreate,
  type SessionCreate,
  type SessionControlRead,
  type SessionRead,
  type Schemas,
} from "./client";

/** Not over yet (queued, or held by a session process): the API says so on each session. */
export const isActive = (session: Pick<SessionRead, "active"> | undefined): boolean =>
  session?.active ?? false;

const POLL_MS = 2000;

export const keys = {
  me: ["me"] as const,
  patients: (q: string, offset: number) => ["patients", q, offset] as const,
  patientsAll: ["patients"] as const,
  patient: (id: number) => ["patient", id] as const,
  patientSessions: (id: number) => ["patient", id, "sessions"] as const,
  patientUnassisted: (id: number) => ["patient", id, "unassisted"] as const,
  protocols: ["protocols"] as const,
  session: (id: number) => ["session", id] as const,
  trials: (id: number) => ["session", id, "trials"] as const,
  events: (id: number) => ["session", id, "events"] as const,
  trialSamples: (id: number, index: number) => ["session", id, "trials", index, "samples"] as const,
};

function sessionIsActive(qc: QueryClient, id: number): boolean {
  return isActive(qc.getQueryData<SessionRead>(keys.session(id)));
}

// ---- auth -----------------------------------------------------------------

export function useMe() {
  return useQuery({
    queryKey: keys.me,
    queryFn: api.me,
    retry: false,
    staleTime: 60_000,
  });
}

export function useLogin() {
  const qc = useQueryClient();
  return useMutation<Awaited<ReturnType<typeof api.login>>, ApiError, LoginRequest>({
    mutationFn: api.login,
    onSuccess: (res) => {
      qc.clear();
      qc.setQueryData(keys.me, res.user);
    },
  });
}

/** Logs out, then reloads on /login so no patient data stays in memory. */
export function useLogout() {
  return useMutation<void, ApiError, void>({
    mutationFn: api.logout,
    onSettled: () => window.location.assign("/login"),
  });
}

// ---- patients ---------------------------------------------------------------

export function usePatients(q: string, offset: number) {
  return useQuery({
    queryKey: keys.patients(q, offset),
    queryFn: () => api.listPatients(q, offset),
    placeholderData: keepPreviousData,
  });
}

export function useCreatePatient() {
  const qc = useQueryClient();
  return useMutation<Awaited<ReturnType<typeof api.createPatient>>, ApiError, PatientCreate>({
    mutationFn: api.createPatient,
    onSuccess: (patient) => {
      qc.setQueryData(keys.patient(patient.id), patient);
      void qc.invalidateQueries({ queryKey: keys.patientsAll });
    },
  });
}

export function usePatient(id: number) {
  return useQuery({
    queryKey: keys.patient(id),
    queryFn: () => api.getPatient(id),
    enabled: Number.isFinite(id),
  });
}

export function usePatientSessions(id: number) {
  return useQuery({
    queryKey: keys.patientSessions(id),
    queryFn: () => api.patientSessions(id),
    enabled: Number.isFinite(id),
    refetchInterval: (query) =>
      query.state.data?.data.some((s) => isActive(s)) ? POLL_MS * 2 : false,
  });
}

/** Unassisted tracking errors at the start and end of each session (oldest first). */
export function usePatientUnassisted(id: number, sessionsActive: boolean) {
  return useQuery({
    queryKey: keys.patientUnassisted(id),
    queryFn: () => api.patientUnassisted(id),
    enabled: Number.isFinite(id),
    refetchInterval: sessionsActive ? POLL_MS * 2 : false,
  });
}

// ---- protocols & sessions -----------------------------------------------------

export function useProtocols() {
  return useQuery({ queryKey: keys.protocols, queryFn: api.protocols, staleTime: 5 * 60_000 });
}

/** The trials of several sessions (one query per session), e.g. for progress over sessions. */
export function useSessionsTrials(ids: number[]) {
  return useQueries({
    queries: ids.map((id) => ({
      queryKey: keys.trials(id),
      queryFn: () => api.sessionTrials(id),
      staleTime: 60_000,
    })),
  });
}

/** The IANA time zone of site `siteId` (undefined until known). */
/** Site id -> its time zone, for a page whose rows may come from several sites. */
export function useSiteZones(): (siteId: number | undefined) => string | undefined {
  const sites = useQuery({ queryKey: ["sites"], queryFn: api.sites, staleTime: 10 * 60_000 });
  return (siteId) => sites.data?.data.find((s) => s.id === siteId)?.time_zone;
}

export function useSiteZone(siteId: number | undefined): string | undefined {
  const sites = useQuery({ queryKey: ["sites"], queryFn: api.sites, staleTime: 10 * 60_000 });
  return sites.data?.data.find((s) => s.id === siteId)?.time_zone;
}

export function usePresets() {
  return useQuery({ queryKey: ["presets"], queryFn: api.presets, staleTime: 5 * 60_000 });
}

export function useDisplayToken(id: number) {
  return useMutation<Schemas["DisplayTokenRead"], ApiError, void>({
    mutationFn: () => api.displayToken(id),
  });
}

/** The patient display's state, polled every second with the display token. */
export function useDisplay(id: number, token: string) {
  return useQuery({
    queryKey: ["display", id, token],
    queryFn: () => api.display(id, token),
    enabled: Number.isFinite(id) && token !== "",
    refetchInterval: 1000,
    retry: false,
  });
}

export function useCreateSession() {
  const qc = useQueryClient();
  return useMutation<SessionRead, ApiError, SessionCreate>({
    mutationFn: api.createSession,
    onSuccess: (session) => {
      qc.setQueryData(keys.session(session.id), session);
      void qc.invalidateQueries({ queryKey: keys.patientSessions(session.patient_id) });
    },
  });
}

export function useSession(id: number) {
  return useQuery({
    queryKey: keys.session(id),
    queryFn: () => api.getSession(id),
    enabled: Number.isFinite(id),
    refetchInterval: (query) => (isActive(query.state.data) ? POLL_MS : false),
  });
}

export function useTrials(id: number) {
  const qc = useQueryClient();
  return useQuery({
    queryKey: keys.trials(id),
    queryFn: () => api.sessionTrials(id),
    enabled: Number.isFinite(id),
    refetchInterval: () => (sessionIsActive(qc, id) ? POLL_MS : false),
  });
}

export type TrialSamples = Schemas["TrialSamples"];

async function fetchTrialSamples(
  sessionId: number,
  index: number,
  maxPoints: number,
): Promise<TrialSamples> {
  const { data, error, response } = await client.GET(
    "/api/sessions/{session_id}/trials/{index}/samples",
    { params: { path: { session_id: sessionId, index }, query: { max_points: maxPoints } } },
  );
  if (!response.ok || error !== undefined || data === undefined) {
    throw new ApiError(response.status, error);
  }
  return data;
}

/** One stored trial's sample columns (decimated by the server to at most `maxPoints`). */
export function useTrialSamples(sessionId: number, index: number, maxPoints = 2000) {
  return useQuery({
    queryKey: [...keys.trialSamples(sessionId, index), maxPoints],
    queryFn: () => fetchTrialSamples(sessionId, index, maxPoints),
    enabled: Number.isFinite(sessionId) && Number.isFinite(index),
  });
}

/** Several stored trials' samples at once, e.g. to overlay them (one query per trial). */
export function useTrialsSamples(sessionId: number, indices: number[], maxPoints = 600) {
  return useQueries({
    queries: indices.map((index) => ({
      queryKey: [...keys.trialSamples(sessionId, index), maxPoints],
      queryFn: () => fetchTrialSamples(sessionId, index, maxPoints),
      enabled: Number.isFinite(sessionId),
    })),
  });
}

export function useSessionEvents(id: number) {
  const qc = useQueryClient();
  return useQuery({
    queryKey: keys.events(id),
    queryFn: () => api.sessionEvents(id),
    enabled: Number.isFinite(id),
    refetchInterval: () => (sessionIsActive(qc, id) ? POLL_MS : false),
  });
}

export function useControl(id: number) {
  const qc = useQueryClient();
  void controlGateway(); // known before the first e-stop, not looked up during it
  return useMutation<SessionControlRead, ApiError, ControlCommand>({
    mutationFn: (command) => api.control(id, command),
    onSuccess: (session) => {
      qc.setQueryData(keys.session(id), session);
    },
    onSettled: () => {
      void qc.invalidateQueries({ queryKey: keys.session(id) });
    },
  });
}

// ---- live stream -------------------------------------------------------------------

export interface LiveFrame {
  type: "frame";
  trial: number;
  phase: string;
  t: number;
  error: number;
  /** What the station applied to the plant (pulse widths, motor torques). */
  commands: Record<string, number>;
  /** Everything else it measured (forces, joint errors, positions), as its kind declares. */
  telemetry: Record<string, number>;
  status: string;
}

export interface LiveStatus {
  type: "status";
  status: string;
  trials_done: number;
}

export type LiveMessage = LiveFrame | LiveStatus;
export type LiveConnection = "idle" | "connecting" | "open" | "closed";

function parseLive(raw: unknown): LiveMessage | null {
  if (typeof raw !== "string") return null;
  try {
    const msg = JSON.parse(raw) as { type?: unknown };
    if (msg && (msg.type === "frame" || msg.type === "status")) return msg as LiveMessage;
  } catch {
    /* ignore malformed messages */
  }
  return null;
}

/**
 * Subscribe to /api/sessions/{id}/live while `active`. Calls `onMessage` for each
 * message, refreshes the session/trials/events queries on status changes, and
 * reconnects with exponential backoff (0.5 s .. 10 s) when the socket closes while
 * the session is still active.
 */
export function useLiveSession(
  id: number,
  active: boolean,
  onMessage: (msg: LiveMessage) => void,
): LiveConnection {
  const qc = useQueryClient();
  const [state, setState] = useState<LiveConnection>("idle");
  const handler = useRef(onMessage);
  useEffect(() => {
    handler.current = onMessage;
  }, [onMessage]);

  useEffect(() => {
    if (!active || !Number.isFinite(id)) {
      setState("idle");
      return;
    }
    let ws: WebSocket | null = null;
    let timer: number | undefined;
    let delay = 500;
    let stopped = false;
    let lastStatus: string | undefined;
    let lastDone: number | undefined;

    const refresh = () => {
      void qc.invalidateQueries({ queryKey: keys.session(id) });
      void qc.invalidateQueries({ queryKey: keys.trials(id) });
      void qc.invalidateQueries({ queryKey: keys.events(id) });
    };

    const connect = () => {
      if (stopped) return;
      setState("connecting");
      ws = new WebSocket(liveSocketUrl(id));
      ws.onopen = () => {
        delay = 500;
        setState("open");
      };
      ws.onmessage = (ev: MessageEvent) => {
        const msg = parseLive(ev.data);
        if (!msg) return;
        const done = msg.type === "status" ? msg.trials_done : lastDone;
        if (msg.status !== lastStatus || done !== lastDone) {
          if (lastStatus !== undefined || msg.type === "status") refresh();
          lastStatus = msg.status;
          lastDone = done;
        }
        handler.current(msg);
      };
      ws.onclose = (ev: CloseEvent) => {
        ws = null;
        if (stopped) return;
        setState("closed");
        refresh();
        // 4401 not logged in / 4404 no such session: retrying will not help.
        if (ev.code === 4401 || ev.code === 4404) return;
        // The effect is torn down (and stops retrying) once the session is no
        // longer active, so a plain retry here is enough.
        timer = window.setTimeout(connect, delay);
        delay = Math.min(delay * 2, 10_000);
      };
    };

    connect();
    return () => {
      stopped = true;
      window.clearTimeout(timer);
      if (ws) {
        ws.onclose = null;
        ws.close();
      }
    };
  }, [id, active, qc]);

  return state;
}
