// In-silico studies (issue 16): TanStack Query hooks over the same openapi-fetch client
// (and its CSRF / login middleware) as ./queries.ts.
import { useMutation, useQuery, useQueryClient } from "@tanstack/react-query";
import { client, unwrap, type Schemas } from "./client";

export type StudyCreate = Schemas["StudyCreate"];
export type StudyRead = Schemas["StudyRead"];
export type StudyList = Schemas["StudyList"];
export type StudyResults = Schemas["StudyResults"];
export type StudyCommand = Schemas["StudyControl"]["command"];
export type OutcomeSummary = Schemas["OutcomeSummary"];
export type Comparison = Schemas["Comparison"];

const POLL_MS = 2000;

export const studyKeys = {
  all: ["studies"] as const,
  study: (id: number) => ["study", id] as const,
  results: (id: number) => ["study", id, "results"] as const,
};

export const studyUrls = {
  resultsCsv: (id: number) => `/api/studies/${id}/results.csv`,
  dictionaryCsv: (id: number) => `/api/studies/${id}/data-dictionary.csv`,
};

export function useStudies() {
  return useQuery({
    queryKey: studyKeys.all,
    queryFn: async () => unwrap<StudyList>(await client.GET("/api/studies")),
  });
}

const running = (s: StudyRead | undefined) => s?.status === "running" || s?.status === "paused";

export function useStudy(id: number | null) {
  return useQuery({
    queryKey: studyKeys.study(id ?? 0),
    enabled: id !== null,
    queryFn: async () =>
      unwrap<StudyRead>(
        await client.GET("/api/studies/{study_id}", { params: { path: { study_id: id ?? 0 } } }),
      ),
    refetchInterval: (q) => (running(q.state.data) ? POLL_MS : false),
  });
}

export function useStudyResults(id: number | null, status: string | undefined) {
  return useQuery({
    queryKey: [...studyKeys.results(id ?? 0), status],
    enabled: id !== null,
    queryFn: async () =>
      unwrap<StudyResults>(
        await client.GET("/api/studies/{study_id}/results", {
          params: { path: { study_id: id ?? 0 } },
        }),
      ),
    refetchInterval: status === "running" ? POLL_MS * 2 : false,
  });
}

export function useCreateStudy() {
  const qc = useQueryClient();
  return useMutation({
    mutationFn: async (body: StudyCreate) =>
      unwrap<StudyRead>(await client.POST("/api/studies", { body })),
    onSuccess: () => qc.invalidateQueries({ queryKey: studyKeys.all }),
  });
}

export function useControlStudy(id: number) {
  const qc = useQueryClient();
  return useMutation({
    mutationFn: async (command: StudyCommand) =>
      unwrap<StudyRead>(
        await client.POST("/api/studies/{study_id}/control", {
          params: { path: { study_id: id } },
          body: { command },
        }),
      ),
    onSuccess: (s) => {
      qc.setQueryData(studyKeys.study(id), s);
      void qc.invalidateQueries({ queryKey: studyKeys.all });
    },
  });
}
