import { useState } from "react";
import { useTranslation } from "react-i18next";
import { exportUrls } from "../api/exports";

/**
 * Every file the API offers for a patient: the progress report (PDF, optional date
 * range), the trials as CSV, the FHIR Bundle, the research archive (tidy CSVs with a
 * REDCap data dictionary) and every trial's samples as a MATLAB .mat file. A
 * researcher's files are pseudonymised by the server (dates shifted, no notes).
 */
export default function ExportsPanel({
  patientId,
  pseudonymised = false,
}: {
  patientId: number;
  pseudonymised?: boolean;
}) {
  const { t } = useTranslation();
  const [since, setSince] = useState("");
  const [until, setUntil] = useState("");
  const range = { since: since || undefined, until: until || undefined };
  const badRange = Boolean(since && until && since > until);
  return (
    <section className="card stack" aria-labelledby="exports-title" data-testid="exports-panel">
      <h2 id="exports-title">{t("exports.title")}</h2>
      <h3>{t("exports.clinical")}</h3>
      <div className="row">
        <label>
          {t("exports.from")} <input type="date" value={since} onChange={(e) => setSince(e.target.value)} data-testid="exports-since" />
        </label>
        <label>
          {t("exports.to")} <input type="date" value={until} onChange={(e) => setUntil(e.target.value)} data-testid="exports-until" />
        </label>
      </div>
      {badRange && (
        <p role="alert" className="error">
          {t("exports.badRange")}
        </p>
      )}
      <p className="row">
        <a
          className={`button primary${badRange ? " disabled" : ""}`}
          href={badRange ? undefined : exportUrls.reportPdf(patientId, range)}
          download
          data-testid="report-pdf"
        >
          {t("exports.reportPdf")}
        </a>
        <a
          className={`button${badRange ? " disabled" : ""}`}
          href={badRange ? undefined : exportUrls.patientTrialsCsv(patientId, range)}
          download
          data-testid="trials-csv"
        >
          {t("exports.trialsCsv")}
        </a>
        <a className="button" href={exportUrls.fhirBundle(patientId)} download data-testid="fhir-bundle">
          {t("exports.fhir")}
        </a>
      </p>
      <h3>{t("exports.research")}</h3>
      <p className="row">
        <a className="button" href={exportUrls.researchZip(patientId)} download data-testid="research-zip">
          {t("exports.researchZip")}
        </a>
        <a className="button" href={exportUrls.timeseriesMat(patientId)} download data-testid="timeseries-mat">
          {t("exports.timeseriesMat")}
        </a>
      </p>
      <p className="muted">{t("exports.researchHint")}</p>
      {pseudonymised && <p className="hint" data-testid="exports-pseudonymised">{t("exports.pseudonymised")}</p>}
      <p className="muted">{t("exports.audited")}</p>
    </section>
  );
}
