import { useState } from "react";
import { exportUrls } from "../api/exports";

/** Progress report (PDF, optional date range), trials as CSV and the FHIR Bundle. */
export default function ExportsPanel({ patientId }: { patientId: number }) {
  const [since, setSince] = useState("");
  const [until, setUntil] = useState("");
  const range = { since: since || undefined, until: until || undefined };
  const badRange = Boolean(since && until && since > until);
  return (
    <section className="card" aria-labelledby="exports-title" data-testid="exports-panel">
      <h2 id="exports-title">Reports and exports</h2>
      <div className="row">
        <label>
          From <input type="date" value={since} onChange={(e) => setSince(e.target.value)} />
        </label>
        <label>
          To <input type="date" value={until} onChange={(e) => setUntil(e.target.value)} />
        </label>
      </div>
      {badRange && (
        <p role="alert" className="error">
          The end date is before the start date.
        </p>
      )}
      <p className="row">
        <a
          className={`button primary${badRange ? " disabled" : ""}`}
          href={badRange ? undefined : exportUrls.reportPdf(patientId, range)}
          download
          data-testid="report-pdf"
        >
          Progress report (PDF)
        </a>
        <a className="button" href={exportUrls.patientTrialsCsv(patientId, range)} download data-testid="trials-csv">
          Trials (CSV)
        </a>
        <a className="button" href={exportUrls.fhirBundle(patientId)} download data-testid="fhir-bundle">
          FHIR Bundle (JSON)
        </a>
      </p>
      <p className="muted">Every export is recorded in the audit trail.</p>
    </section>
  );
}
