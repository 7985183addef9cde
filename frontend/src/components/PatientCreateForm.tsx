import { useState, type FormEvent } from "react";
import { useTranslation } from "react-i18next";
import { useNavigate } from "react-router-dom";
import type { PatientCreate } from "../api/client";
import { useCreatePatient } from "../api/queries";
import { ErrorMessages, FieldError } from "./ErrorMessages";

type Side = PatientCreate["affected_side"];

const DEFAULT_UPPER_ARM = "0.30";
const DEFAULT_FOREARM = "0.27";

export default function PatientCreateForm() {
  const [code, setCode] = useState("");
  const [side, setSide] = useState<Side>("left");
  const [birthYear, setBirthYear] = useState("");
  const [strokeDate, setStrokeDate] = useState("");
  const [upperArm, setUpperArm] = useState(DEFAULT_UPPER_ARM);
  const [forearm, setForearm] = useState(DEFAULT_FOREARM);
  const create = useCreatePatient();
  const navigate = useNavigate();
  const { t } = useTranslation();
  const err = create.error;

  const onSubmit = (e: FormEvent) => {
    e.preventDefault();
    const body: PatientCreate = {
      code: code.trim(),
      affected_side: side,
      birth_year: birthYear.trim() === "" ? null : Number(birthYear),
      stroke_date: strokeDate === "" ? null : strokeDate,
      upper_arm_length_m: upperArm.trim() === "" ? Number(DEFAULT_UPPER_ARM) : Number(upperArm),
      forearm_length_m: forearm.trim() === "" ? Number(DEFAULT_FOREARM) : Number(forearm),
      max_pulse_width_us: 300, // the server default (the ceiling)
      notes: "",
    };
    create.mutate(body, { onSuccess: (p) => navigate(`/patients/${p.id}`) });
  };

  const describedBy = (field: string) =>
    err?.fieldErrors[field]?.length ? `${field}-error` : undefined;

  return (
    <form className="card form-grid" onSubmit={onSubmit} noValidate aria-labelledby="create-patient-title">
      <h2 id="create-patient-title">{t("newPatient.title")}</h2>

      <div className="field">
        <label htmlFor="patient-code">{t("patients.code")}</label>
        <input
          id="patient-code"
          data-testid="patient-code"
          required
          maxLength={40}
          value={code}
          aria-describedby={`code-hint ${describedBy("code") ?? ""}`.trim()}
          onChange={(e) => setCode(e.target.value)}
        />
        <span className="hint" id="code-hint">
          {t("newPatient.codeHint")}
        </span>
        <FieldError error={err} field="code" />
      </div>

      <div className="field">
        <label htmlFor="patient-side">{t("patient.affectedSide")}</label>
        <select
          id="patient-side"
          data-testid="patient-side"
          value={side}
          onChange={(e) => setSide(e.target.value === "right" ? "right" : "left")}
        >
          <option value="left">{t("common.side.left")}</option>
          <option value="right">{t("common.side.right")}</option>
        </select>
        <FieldError error={err} field="affected_side" />
      </div>

      <div className="field">
        <label htmlFor="patient-birth-year">{t("patient.birthYear")}</label>
        <input
          id="patient-birth-year"
          data-testid="patient-birth-year"
          type="number"
          min={1900}
          max={2100}
          step={1}
          value={birthYear}
          aria-describedby={describedBy("birth_year")}
          onChange={(e) => setBirthYear(e.target.value)}
        />
        <FieldError error={err} field="birth_year" />
      </div>

      <div className="field">
        <label htmlFor="patient-stroke-date">{t("patient.strokeDate")}</label>
        <input
          id="patient-stroke-date"
          data-testid="patient-stroke-date"
          type="date"
          value={strokeDate}
          aria-describedby={describedBy("stroke_date")}
          onChange={(e) => setStrokeDate(e.target.value)}
        />
        <FieldError error={err} field="stroke_date" />
      </div>

      <div className="field">
        <label htmlFor="patient-upper-arm">{t("newPatient.upperArm")}</label>
        <input
          id="patient-upper-arm"
          data-testid="patient-upper-arm"
          type="number"
          step="any"
          min={0.15}
          max={0.5}
          value={upperArm}
          aria-describedby={describedBy("upper_arm_length_m")}
          onChange={(e) => setUpperArm(e.target.value)}
        />
        <FieldError error={err} field="upper_arm_length_m" />
      </div>

      <div className="field">
        <label htmlFor="patient-forearm">{t("newPatient.forearm")}</label>
        <input
          id="patient-forearm"
          data-testid="patient-forearm"
          type="number"
          step="any"
          min={0.15}
          max={0.45}
          value={forearm}
          aria-describedby={describedBy("forearm_length_m")}
          onChange={(e) => setForearm(e.target.value)}
        />
        <FieldError error={err} field="forearm_length_m" />
      </div>

      <ErrorMessages error={err} testId="patient-create-error" />

      <div className="actions">
        <button
          type="submit"
          className="primary"
          data-testid="patient-create"
          disabled={create.isPending}
        >
          {create.isPending ? t("newPatient.creating") : t("newPatient.create")}
        </button>
      </div>
    </form>
  );
}
