// Download and replay URLs of the export routes (issue 7). Downloads are plain GET links
// (the session cookie carries the login); each path is checked against the OpenAPI
// schema, so a renamed route fails the build here rather than at a click.
import { useQuery } from "@tanstack/react-query";
import { ApiError } from "./client";
import type { paths } from "./schema";

type Path = keyof paths;

function fill<P extends Path>(path: P, params: Record<string, number>, query?: URLSearchParams) {
  let url: string = path;
  for (const [name, value] of Object.entries(params)) {
    url = url.replace(`{${name}}`, encodeURIComponent(String(value)));
  }
  const q = query?.toString();
  return q ? `${url}?${q}` : url;
}

export interface DateRange {
  since?: string; // YYYY-MM-DD
  until?: string;
}

function rangeQuery(range: DateRange): URLSearchParams {
  const q = new URLSearchParams();
  if (range.since) q.set("since", range.since);
  if (range.until) q.set("until", range.until);
  return q;
}

export const exportUrls = {
  reportPdf: (patientId: number, range: DateRange = {}) =>
    fill("/api/patients/{patient_id}/report.pdf", { patient_id: patientId }, rangeQuery(range)),
  patientTrialsCsv: (patientId: number, range: DateRange = {}) =>
    fill("/api/patients/{patient_id}/trials.csv", { patient_id: patientId }, rangeQuery(range)),
  fhirBundle: (patientId: number) => fill("/api/patients/{patient_id}/fhir", { patient_id: patientId }),
  /** Tidy CSVs with a REDCap data dictionary (dates shifted for a researcher). */
  researchZip: (patientId: number) =>
    fill("/api/patients/{patient_id}/research.zip", { patient_id: patientId }),
  /** Every trial's samples as a MATLAB .mat file. */
  timeseriesMat: (patientId: number) =>
    fill("/api/patients/{patient_id}/timeseries.mat", { patient_id: patientId }),
  sessionTrialsCsv: (sessionId: number) =>
    fill("/api/sessions/{session_id}/trials.csv", { session_id: sessionId }),
  trialSamplesCsv: (sessionId: number, index: number) =>
    fill("/api/sessions/{session_id}/trials/{index}/samples.csv", { session_id: sessionId, index }),
  /** viser's client page playing the trial's recording (for an iframe). */
  replayPlayer: (sessionId: number, index: number) => {
    const recording = fill("/api/sessions/{session_id}/trials/{index}/replay/recording.viser", {
      session_id: sessionId,
      index,
    });
    const page = fill("/api/sessions/{session_id}/trials/{index}/replay/", {
      session_id: sessionId,
      index,
    });
    return `${page}?playbackPath=${encodeURIComponent(recording)}`;
  },
  replayRecording: (sessionId: number, index: number) =>
    fill("/api/sessions/{session_id}/trials/{index}/replay/recording.viser", {
      session_id: sessionId,
      index,
    }),
  replayHtml: (sessionId: number, index: number) =>
    fill("/api/sessions/{session_id}/trials/{index}/replay.html", { session_id: sessionId, index }),
};

/**
 * Build (or fetch the cached) replay recording before the player opens it, so that a
 * trial that cannot be replayed says why instead of showing an empty player.
 */
export function useReplayCheck(sessionId: number, index: number, enabled: boolean) {
  return useQuery({
    queryKey: ["replay", sessionId, index],
    enabled,
    retry: false,
    staleTime: Infinity,
    queryFn: async () => {
      const response = await fetch(exportUrls.replayRecording(sessionId, index), {
        credentials: "same-origin",
      });
      if (!response.ok) {
        let body: unknown = undefined;
        try {
          body = await response.json();
        } catch {
          body = undefined;
        }
        throw new ApiError(response.status, body);
      }
      return response.headers.get("content-length") ?? "";
    },
  });
}
