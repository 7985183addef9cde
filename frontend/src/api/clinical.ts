// Clinical records: assessments, sites, users, audit. TanStack Query hooks over the
// same openapi-fetch client (and its CSRF / login middleware) as ./queries.ts.
import { keepPreviousData, useMutation, useQuery, useQueryClient } from "@tanstack/react-query";
import { ApiError, client, type Schemas } from "./client";

export type AssessmentRead = Schemas["AssessmentRead"];
export type AssessmentCreate = Schemas["AssessmentCreate"];
export type AssessmentCorrection = Schemas["AssessmentCorrection"];
export type InstrumentInfo = Schemas["InstrumentInfo"];
export type VersionRead = Schemas["VersionRead"];
export type SiteRead = Schemas["SiteRead"];
export type SiteCreate = Schemas["SiteCreate"];
export type UserAdminRead = Schemas["UserAdminRead"];
export type UserCreate = Schemas["UserCreate"];
export type UserUpdate = Schemas["UserUpdate"];
export type AuditRead = Schemas["AuditRead"];
export type AuditList = Schemas["AuditList"];
export type Instrument = AssessmentCreate["instrument"];
export type Phase = AssessmentCreate["phase"];

interface FetchResult {
  data?: unknown;
  error?: unknown;
  response: Response;
}
type Init = { body?: unknown; params?: { query?: Record<string, unknown> } };
type Call = (url: string, init?: Init) => Promise<FetchResult>;
const call = {
  GET: client.GET as unknown as Call,
  POST: client.POST as unknown as Call,
  PUT: client.PUT as unknown as Call,
  PATCH: client.PATCH as unknown as Call,
};

async function request<T>(method: keyof typeof call, url: string, init?: Init): Promise<T> {
  const result = await call[method](url, init);
  if (!result.response.ok || result.error !== undefined) {
    throw new ApiError(result.response.status, result.error);
  }
  return result.data as T;
}

const id = (n: number) => encodeURIComponent(String(n));

export const clinicalKeys = {
  instruments: ["instruments"] as const,
  assessments: (patientId: number) => ["patient", patientId, "assessments"] as const,
  assessment: (aid: number) => ["assessment", aid] as const,
  versions: (aid: number) => ["assessment", aid, "versions"] as const,
  sites: ["sites"] as const,
  users: ["users"] as const,
  audit: (filters: AuditFilters) => ["audit", filters] as const,
};

export function useInstruments() {
  return useQuery({
    queryKey: clinicalKeys.instruments,
    queryFn: () => request<Schemas["InstrumentCatalog"]>("GET", "/api/instruments"),
    staleTime: Infinity,
  });
}

export function useAssessments(patientId: number) {
  return useQuery({
    queryKey: clinicalKeys.assessments(patientId),
    queryFn: () =>
      request<Schemas["AssessmentList"]>("GET", `/api/patients/${id(patientId)}/assessments`),
    enabled: Number.isFinite(patientId),
  });
}

export function useCreateAssessment(patientId: number) {
  const qc = useQueryClient();
  return useMutation<AssessmentRead, ApiError, AssessmentCreate>({
    mutationFn: (body) =>
      request<AssessmentRead>("POST", `/api/patients/${id(patientId)}/assessments`, { body }),
    onSuccess: () => void qc.invalidateQueries({ queryKey: clinicalKeys.assessments(patientId) }),
  });
}

export function useAssessment(aid: number) {
  return useQuery({
    queryKey: clinicalKeys.assessment(aid),
    queryFn: () => request<AssessmentRead>("GET", `/api/assessments/${id(aid)}`),
    enabled: Number.isFinite(aid),
  });
}

export function useVersions(aid: number) {
  return useQuery({
    queryKey: clinicalKeys.versions(aid),
    queryFn: () => request<Schemas["VersionList"]>("GET", `/api/assessments/${id(aid)}/versions`),
    enabled: Number.isFinite(aid),
  });
}

export function useCorrectAssessment(aid: number) {
  const qc = useQueryClient();
  return useMutation<AssessmentRead, ApiError, AssessmentCorrection>({
    mutationFn: (body) => request<AssessmentRead>("PUT", `/api/assessments/${id(aid)}`, { body }),
    onSuccess: (row) => {
      qc.setQueryData(clinicalKeys.assessment(aid), row);
      void qc.invalidateQueries({ queryKey: clinicalKeys.versions(aid) });
      void qc.invalidateQueries({ queryKey: clinicalKeys.assessments(row.patient_id) });
    },
  });
}

export function useSites() {
  return useQuery({
    queryKey: clinicalKeys.sites,
    queryFn: () => request<Schemas["SiteList"]>("GET", "/api/sites"),
  });
}

export function useCreateSite() {
  const qc = useQueryClient();
  return useMutation<SiteRead, ApiError, SiteCreate>({
    mutationFn: (body) => request<SiteRead>("POST", "/api/sites", { body }),
    onSuccess: () => void qc.invalidateQueries({ queryKey: clinicalKeys.sites }),
  });
}

export function useUsers() {
  return useQuery({
    queryKey: clinicalKeys.users,
    queryFn: () =>
      request<Schemas["UserList"]>("GET", "/api/users", { params: { query: { limit: 500 } } }),
  });
}

export function useCreateUser() {
  const qc = useQueryClient();
  return useMutation<UserAdminRead, ApiError, UserCreate>({
    mutationFn: (body) => request<UserAdminRead>("POST", "/api/users", { body }),
    onSuccess: () => void qc.invalidateQueries({ queryKey: clinicalKeys.users }),
  });
}

export function useUpdateUser() {
  const qc = useQueryClient();
  return useMutation<UserAdminRead, ApiError, { userId: number; body: UserUpdate }>({
    mutationFn: ({ userId, body }) =>
      request<UserAdminRead>("PATCH", `/api/users/${id(userId)}`, { body }),
    onSuccess: () => void qc.invalidateQueries({ queryKey: clinicalKeys.users }),
  });
}

export interface AuditFilters {
  user_id?: number;
  action?: string;
  object_type?: string;
  object_id?: string;
  since?: string;
  until?: string;
  offset: number;
}

export function useAudit(filters: AuditFilters) {
  const query: Record<string, unknown> = { limit: 50 };
  for (const [k, v] of Object.entries(filters)) if (v !== undefined && v !== "") query[k] = v;
  return useQuery({
    queryKey: clinicalKeys.audit(filters),
    queryFn: () => request<AuditList>("GET", "/api/audit", { params: { query } }),
    placeholderData: keepPreviousData,
  });
}
