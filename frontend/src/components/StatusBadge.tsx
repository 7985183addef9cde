import { useTranslation } from "react-i18next";

/** A session's (or study's) status, in the catalogue's words; the class keeps the API's. */
export function StatusBadge({ status, testId }: { status: string; testId?: string }) {
  const { t } = useTranslation();
  return (
    <span className={`badge badge-${status}`} data-testid={testId}>
      {t(`status.${status}`, { defaultValue: status })}
    </span>
  );
}
