import { useEffect, useState } from "react";
import { Link } from "react-router-dom";
import { useMe, usePatients } from "../api/queries";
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

  return (
    <div className="two-col">
      <section aria-labelledby="patients-title">
        <h1 id="patients-title">Patients</h1>
        <div className="field search">
          <label htmlFor="patient-search">Search by code</label>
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
            Could not load patients: {patients.error.message}
          </p>
        )}
        <table className="table" data-testid="patient-table">
          <thead>
            <tr>
              <th scope="col">Code</th>
              <th scope="col">Affected side</th>
              <th scope="col">Birth year</th>
              <th scope="col">Stroke date</th>
              <th scope="col">Created</th>
            </tr>
          </thead>
          <tbody>
            {rows.map((p) => (
              <tr key={p.id} data-testid="patient-row">
                <td>
                  <Link to={`/patients/${p.id}`}>{p.code}</Link>
                </td>
                <td>{p.affected_side}</td>
                <td>{p.birth_year ?? "—"}</td>
                <td>{p.stroke_date ?? "—"}</td>
                <td>{fmtDateTime(p.created_at)}</td>
              </tr>
            ))}
            {!patients.isPending && rows.length === 0 && (
              <tr>
                <td colSpan={5} className="muted">
                  {q ? `No patients match “${q}”.` : "No patients yet."}
                </td>
              </tr>
            )}
            {patients.isPending && (
              <tr>
                <td colSpan={5} className="muted">
                  Loading…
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
            Previous
          </button>
          <span aria-live="polite">
            {count === 0
              ? "0 patients"
              : `${offset + 1}–${Math.min(offset + rows.length, count)} of ${count}`}
          </span>
          <button
            type="button"
            disabled={offset + PAGE >= count}
            onClick={() => setOffset(offset + PAGE)}
          >
            Next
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
