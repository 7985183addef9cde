import type { ApiError } from "../api/client";

/**
 * Lists the messages of a failed request: a problem document's `detail`, or for a 422
 * one line per invalid field of its `errors` (see `ApiError`).
 */
export function ErrorMessages({ error, testId }: { error: ApiError | null; testId?: string }) {
  if (!error) return null;
  return (
    <div role="alert" className="error" data-testid={testId}>
      {error.messages.length === 1 ? (
        <p>{error.messages[0]}</p>
      ) : (
        <ul>
          {error.messages.map((m, i) => (
            <li key={i}>{m}</li>
          ))}
        </ul>
      )}
    </div>
  );
}

/** Inline messages for one form field (from a 422 problem document's `errors`). */
export function FieldError({ error, field }: { error: ApiError | null; field: string }) {
  const msgs = error?.fieldErrors[field];
  if (!msgs?.length) return null;
  return (
    <span className="field-error" id={`${field}-error`} role="alert">
      {msgs.join("; ")}
    </span>
  );
}
