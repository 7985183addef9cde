import { useState } from "react";
import { useTranslation } from "react-i18next";
import { Link } from "react-router-dom";
import type { PatientRead } from "../../api/client";
import { useAssessments, useCreateAssessment, useInstruments, type Instrument } from "../../api/clinical";
import { useMe } from "../../api/queries";
import { instrumentName } from "../../format";
import AssessmentForm from "./AssessmentForm";
import TotalsChart from "./TotalsChart";

/** FMA-UE and ARAT of one patient: charts of totals, the list, and the entry form. */
export default function ClinicalPanel({ patient }: { patient: PatientRead }) {
  const instruments = useInstruments();
  const assessments = useAssessments(patient.id);
  const create = useCreateAssessment(patient.id);
  const me = useMe();
  const { t } = useTranslation();
  const [entering, setEntering] = useState<Instrument | null>(null);
  const canWrite = me.data?.role === "admin" || me.data?.role === "therapist";
  const rows = assessments.data?.data ?? [];
  const catalog = instruments.data?.data ?? [];
  const info = catalog.find((c) => c.instrument === entering);

  return (
    <section className="card stack" aria-labelledby="assessments-title">
      <h2 id="assessments-title">{t("assessments.title")}</h2>
      {assessments.isError && <p role="alert" className="error">{t("assessments.loadError", { message: assessments.error.message })}</p>}
      <div className="charts">
        {catalog.map((c) => (
          <TotalsChart key={c.instrument} info={c} rows={rows.filter((r) => r.instrument === c.instrument)} />
        ))}
      </div>
      {rows.length > 0 && (
      <table className="table compact" data-testid="assessments-table">
        <thead>
          <tr>
            <th scope="col">{t("assessments.date")}</th>
            <th scope="col">{t("assessments.instrument")}</th>
            <th scope="col">{t("assessments.phase")}</th>
            <th scope="col">{t("assessments.arm")}</th>
            <th scope="col">{t("assessments.total")}</th>
            <th scope="col">{t("assessments.version")}</th>
            <th scope="col">{t("assessments.assessor")}</th>
          </tr>
        </thead>
        <tbody>
          {rows.map((r) => (
            <tr key={r.id}>
              <td><Link to={`/assessments/${r.id}`}>{r.assessed_on}</Link></td>
              <td>{instrumentName(r.instrument)}</td>
              <td>{t(`assessments.phases.${r.phase}`)}</td>
              <td>{t(`common.side.${r.arm}`)}</td>
              <td data-testid={`assessment-total-${r.id}`}>{r.total} / {r.max_total}</td>
              <td>{r.version}</td>
              <td>{r.assessor}</td>
            </tr>
          ))}
        </tbody>
      </table>
      )}
      {canWrite && (
        <p>
          <button type="button" onClick={() => setEntering("fmaue")} data-testid="new-fmaue">{t("assessments.newFmaue")}</button>{" "}
          <button type="button" onClick={() => setEntering("arat")} data-testid="new-arat">{t("assessments.newArat")}</button>
        </p>
      )}
      {info && (
        <AssessmentForm
          key={info.instrument}
          info={info}
          defaultArm={patient.affected_side}
          pending={create.isPending}
          error={create.error}
          onSubmit={(v) =>
            create.mutate(
              { instrument: info.instrument, assessed_on: v.assessed_on, assessor: v.assessor, phase: v.phase, arm: v.arm, items: v.items, notes: v.notes },
              { onSuccess: () => setEntering(null) },
            )
          }
        />
      )}
    </section>
  );
}
