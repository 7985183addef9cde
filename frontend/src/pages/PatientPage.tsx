import { useRef, type KeyboardEvent, type ReactNode } from "react";
import { useTranslation } from "react-i18next";
import { Link, useParams, useSearchParams } from "react-router-dom";
import { isActive, useMe, usePatient, usePatientSessions, useSiteZone } from "../api/queries";
import AdherenceByWeek from "../components/AdherenceByWeek";
import ExportsPanel from "../components/ExportsPanel";
import ProgressPanel from "../components/ProgressPanel";
import SessionsTable from "../components/SessionsTable";
import ClinicalPanel from "../components/clinical/ClinicalPanel";
import StartSessionForm from "../components/StartSessionForm";
import UnassistedTrackingPanel from "../components/UnassistedTrackingPanel";
import { fmtDateTime, parseId, zoneName } from "../format";

const TABS = ["progress", "sessions", "assessments", "exports", "start"] as const;
type Tab = (typeof TABS)[number];

/**
 * The patient page's tabs (the WAI-ARIA tabs pattern): one tab stop, the arrow keys,
 * Home and End move between tabs and select them; the selected tab is in the URL
 * (`?tab=`), so a link opens it. Every panel stays mounted (a half-filled start form
 * survives a look at the progress), the others hidden.
 */
function Tabs({ tabs, panels }: { tabs: Tab[]; panels: Record<Tab, ReactNode> }) {
  const { t } = useTranslation();
  const [params, setParams] = useSearchParams();
  const asked = params.get("tab") as Tab | null;
  const active: Tab = asked && tabs.includes(asked) ? asked : (tabs[0] ?? "progress");
  const refs = useRef<Partial<Record<Tab, HTMLButtonElement | null>>>({});
  const select = (tab: Tab, focus = false) => {
    setParams(
      (p) => {
        const next = new URLSearchParams(p);
        if (tab === tabs[0]) next.delete("tab");
        else next.set("tab", tab);
        return next;
      },
      { replace: true },
    );
    if (focus) refs.current[tab]?.focus();
  };
  const onKeyDown = (e: KeyboardEvent<HTMLDivElement>) => {
    const k = tabs.indexOf(active);
    const to: Record<string, number> = {
      ArrowRight: (k + 1) % tabs.length,
      ArrowLeft: (k - 1 + tabs.length) % tabs.length,
      Home: 0,
      End: tabs.length - 1,
    };
    const next = tabs[to[e.key] ?? -1];
    if (!next) return;
    e.preventDefault();
    select(next, true);
  };
  return (
    <>
      <div role="tablist" aria-label={t("patient.sections")} className="tabs" onKeyDown={onKeyDown}>
        {tabs.map((tab) => (
          <button
            key={tab}
            type="button"
            role="tab"
            id={`tab-${tab}`}
            aria-controls={`panel-${tab}`}
            aria-selected={tab === active}
            tabIndex={tab === active ? 0 : -1}
            ref={(el) => {
              refs.current[tab] = el;
            }}
            onClick={() => select(tab)}
            data-testid={`patient-tab-${tab}`}
          >
            {t(`patient.${tab}`)}
          </button>
        ))}
      </div>
      {tabs.map((tab) => (
        <div
          key={tab}
          role="tabpanel"
          id={`panel-${tab}`}
          aria-labelledby={`tab-${tab}`}
          hidden={tab !== active}
          tabIndex={0}
          className="stack tabpanel"
          data-testid={`patient-panel-${tab}`}
        >
          {panels[tab]}
        </div>
      ))}
    </>
  );
}

export default function PatientPage() {
  const id = parseId(useParams().id);
  const patient = usePatient(id);
  const sessions = usePatientSessions(id);
  const role = useMe().data?.role;
  const canWrite = role === "admin" || role === "therapist";
  const { t } = useTranslation();
  const zone = useSiteZone(patient.data?.site_id);

  if (!Number.isFinite(id)) return <p className="error">{t("patient.invalid")}</p>;
  if (patient.isPending) return <p className="page-status">{t("patient.loading")}</p>;
  if (patient.isError) {
    return (
      <section>
        <p role="alert" className="error">
          {t("patient.loadError", { message: patient.error.message })}
        </p>
        <Link to="/patients">{t("common.backToPatients")}</Link>
      </section>
    );
  }
  const p = patient.data;
  const estimated = (yes: boolean) => (yes ? ` ${t("patient.estimated")}` : "");
  const length = (m: number, yes: boolean) => `${t("patient.metres", { value: m.toFixed(3) })}${estimated(yes)}`;
  const list = sessions.data?.data ?? [];
  const tabs = TABS.filter((tab) => tab !== "start" || (canWrite && !p.archived_at));
  const panels: Record<Tab, ReactNode> = {
    progress: <ProgressPanel patientId={p.id} sessions={list} />,
    sessions: (
      <>
        <section className="card" aria-labelledby="sessions-title">
          <h2 id="sessions-title">{t("patient.sessionsTitle")}</h2>
          <p className="hint" data-testid="sessions-zone">
            {t("common.timesIn", { zone: zoneName(zone) })}
          </p>
          {sessions.isError && (
            <p role="alert" className="error">
              {t("patient.sessionsError", { message: sessions.error.message })}
            </p>
          )}
          {sessions.data && <AdherenceByWeek sessions={list} timeZone={zone} />}
          {sessions.data && <SessionsTable sessions={list} timeZone={zone} />}
        </section>
        <UnassistedTrackingPanel
          patientId={p.id}
          sessionsActive={list.some((s) => isActive(s))}
          timeZone={zone}
        />
      </>
    ),
    assessments: <ClinicalPanel patient={p} />,
    exports: <ExportsPanel patientId={p.id} pseudonymised={role === "researcher"} />,
    start: <StartSessionForm patientId={p.id} />,
  };
  return (
    <div className="stack">
      <p>
        <Link to="/patients">{t("patient.back")}</Link>
      </p>
      <section className="card" aria-labelledby="patient-title">
        <h1 id="patient-title" data-testid="patient-code-heading">
          {t("patient.title", { code: p.code })}
        </h1>
        <dl className="facts" data-testid="patient-demographics">
          <div>
            <dt>{t("patient.affectedSide")}</dt>
            <dd>{t(`common.side.${p.affected_side}`)}</dd>
          </div>
          <div>
            <dt>{t("patient.birthYear")}</dt>
            <dd>{p.birth_year ?? "—"}</dd>
          </div>
          <div>
            <dt>{t("patient.strokeDate")}</dt>
            <dd>{p.stroke_date ?? "—"}</dd>
          </div>
          <div>
            <dt>{t("patient.upperArm")}</dt>
            <dd>{length(p.upper_arm_length_m, p.upper_arm_estimated)}</dd>
          </div>
          <div>
            <dt>{t("patient.forearm")}</dt>
            <dd>{length(p.forearm_length_m, p.forearm_estimated)}</dd>
          </div>
          <div>
            <dt>{t("patient.hand")}</dt>
            <dd>{length(p.hand_length_m, p.hand_estimated)}</dd>
          </div>
          <div>
            <dt>{t("patient.sex")}</dt>
            <dd>{p.sex ? t(`common.sex.${p.sex}`) : "—"}</dd>
          </div>
          <div>
            <dt>{t("patient.dominantSide")}</dt>
            <dd>{p.dominant_side ? t(`common.side.${p.dominant_side}`) : "—"}</dd>
          </div>
          <div>
            <dt>{t("patient.strokeType")}</dt>
            <dd>{p.stroke_type ? t(`common.strokeType.${p.stroke_type}`) : "—"}</dd>
          </div>
          <div>
            <dt>{t("patient.heightMass")}</dt>
            <dd>
              {p.height_m ? t("patient.metres", { value: p.height_m }) : "—"} /{" "}
              {p.mass_kg ? t("patient.kilograms", { value: p.mass_kg }) : "—"}
            </dd>
          </div>
          <div>
            <dt>{t("patient.maxPulseWidth")}</dt>
            <dd data-testid="patient-max-pw">{t("patient.microseconds", { value: p.max_pulse_width_us })}</dd>
          </div>
          <div>
            <dt>{t("patient.registered")}</dt>
            <dd>{fmtDateTime(p.created_at, zone)}</dd>
          </div>
        </dl>
        {p.notes ? (
          <p className="notes" data-testid="patient-notes">
            {p.notes}
          </p>
        ) : null}
        {p.archived_at ? (
          <p className="hint">{t("patient.archived", { time: fmtDateTime(p.archived_at, zone) })}</p>
        ) : null}
      </section>
      <Tabs tabs={tabs} panels={panels} />
    </div>
  );
}
