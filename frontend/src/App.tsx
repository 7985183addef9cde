import { useTranslation } from "react-i18next";
import { Link, Navigate, Route, Routes } from "react-router-dom";
import Layout from "./components/Layout";
import LoginPage from "./pages/LoginPage";
import PatientsPage from "./pages/PatientsPage";
import PatientPage from "./pages/PatientPage";
import SessionPage from "./pages/SessionPage";
import AssessmentPage from "./pages/AssessmentPage";
import AdminPage from "./pages/AdminPage";
import AuditPage from "./pages/AuditPage";
import TrialPage from "./pages/TrialPage";
import DisplayPage from "./pages/DisplayPage";
import StudiesPage from "./pages/StudiesPage";

function NotFound() {
  const { t } = useTranslation();
  return (
    <section data-testid="not-found">
      <h1>{t("app.notFound")}</h1>
      <p>
        <Link to="/patients">{t("common.backToPatients")}</Link>
      </p>
    </section>
  );
}

export default function App() {
  return (
    <Routes>
      <Route path="/login" element={<LoginPage />} />
      {/* The patient display: its own full screen, a display token instead of a login. */}
      <Route path="/display/:id" element={<DisplayPage />} />
      <Route element={<Layout />}>
        <Route index element={<PatientsPage />} />
        <Route path="patients" element={<PatientsPage />} />
        <Route path="patients/:id" element={<PatientPage />} />
        <Route path="sessions/:id" element={<SessionPage />} />
        <Route path="assessments/:id" element={<AssessmentPage />} />
        <Route path="admin" element={<AdminPage />} />
        <Route path="audit" element={<AuditPage />} />
        <Route path="studies" element={<StudiesPage />} />
        <Route path="sessions/:id/trials/:index" element={<TrialPage />} />
        <Route path="index.html" element={<Navigate to="/" replace />} />
        <Route path="*" element={<NotFound />} />
      </Route>
    </Routes>
  );
}
