import { useEffect, useState } from "react";
import { useTranslation } from "react-i18next";
import { Link } from "react-router-dom";
import { useMe, usePatients, useSiteZones } from "../api/queries";
import PatientCreateForm from "../components/PatientCreateForm";
import { fmtDateTime } from "../format";

const PAGE = 50;

function useDebounced<T>(value: T, ms: number): T {
  const [v, setV] = useState(value);
  useEffect(() => {
    const t = window.setTimeout(() => setV(value), ms);
    return () => window.clearTimeout(t);
  }, [value, ms]);
  return v;
}

export default function PatientsPage() {
  const role = useMe().data?.role;
  const canWrite = role === "admin" || role === "therapist";
  const [search, setSearch] = useState("");
  const q = useDebounced(search.trim(), 250);
  const [offset, setOffset] = useState(0);
  useEffect(() => setOffset(0), [q]);
  const patients = usePatients(q, offset);
  const count = patients.data?.count ?? 0;
  const rows = patients.data?.data ?? [];
  const zoneOf = useSiteZones();
  const { t } = useTranslation();

  return (
    <div className="two-col">
      <section aria-labelledby="patients-title">
        <h1 id="patients-title">{t("patients.title")}</h1>
        <div className="field search">
          <label htmlFor="patient-search">{t("patients.search")}</label>
          <input
            id="patient-search"
            data-testid="patient-search"
            type="search"
            maxLength={40}
            value={search}
            onChange={(e) => setSearch(e.target.value)}
          />
        </div>
        {patients.isError && (
          <p role="alert" className="error">
            {t("patients.loadError", { message: patients.error.message })}
          </p>
        )}
        <table className="table" data-testid="patient-table">
          <thead>
            <tr>
              <th scope="col">{t("patients.code")}</th>
              <th scope="col">{t("patient.affectedSide")}</th>
              <th scope="col">{t("patient.birthYear")}</th>
              <th scope="col">{t("patient.strokeDate")}</th>
              <th scope="col">{t("patients.created")}</th>
            </tr>
          </thead>
          <tbody>
            {rows.map((p) => (
              <tr key={p.id} data-testid="patient-row">
                <td>
                  <Link to={`/patients/${p.id}`}>{p.code}</Link>
                </td>
                <td>{t(`common.side.${p.affected_side}`)}</td>
                <td>{p.birth_year ?? "—"}</td>
                <td>{p.stroke_date ?? "—"}</td>
                <td>{fmtDateTime(p.created_at, zoneOf(p.site_id))}</td>
              </tr>
            ))}
            {!patients.isPending && rows.length === 0 && (
              <tr>
                <td colSpan={5} className="muted">
                  {q ? t("patients.noMatch", { q }) : t("patients.none")}
                </td>
              </tr>
            )}
            {patients.isPending && (
              <tr>
                <td colSpan={5} className="muted">
                  {t("common.loading")}
                </td>
              </tr>
            )}
          </tbody>
        </table>
        <div className="pager">
          <button
            type="button"
            disabled={offset === 0}
            onClick={() => setOffset(Math.max(0, offset - PAGE))}
          >
            {t("patients.previous")}
          </button>
          <span aria-live="polite">
            {count === 0
              ? t("patients.countNone")
              : t("patients.range", { from: offset + 1, to: Math.min(offset + rows.length, count), count })}
          </span>
          <button
            type="button"
            disabled={offset + PAGE >= count}
            onClick={() => setOffset(offset + PAGE)}
          >
            {t("patients.next")}
          </button>
        </div>
      </section>
      {canWrite && (
        <aside>
          <PatientCreateForm />
        </aside>
      )}
    </div>
  );
}
