import { useEffect } from "react";
import { useTranslation } from "react-i18next";
import { useControl } from "../api/queries";

/**
 * Emergency stop: fixed on screen while the session can move, never disabled, no
 * confirmation. It is the first focusable element of the session page, and the
 * Escape key presses it from anywhere on the page (documented beside it).
 */
export default function EstopButton({ sessionId }: { sessionId: number }) {
  const { t } = useTranslation();
  const estop = useControl(sessionId);
  const { mutate } = estop;
  useEffect(() => {
    const onKey = (e: KeyboardEvent) => {
      if (e.key === "Escape" && !e.repeat) {
        e.preventDefault();
        mutate("estop");
      }
    };
    window.addEventListener("keydown", onKey);
    return () => window.removeEventListener("keydown", onKey);
  }, [mutate]);
  return (
    <div className="estop-dock">
      <button
        type="button"
        className="estop"
        data-testid="estop"
        aria-describedby="estop-help"
        aria-keyshortcuts="Escape"
        onClick={() => estop.mutate("estop")}
      >
        {t("estop.button")}
      </button>
      <span id="estop-help" className="estop-help" data-testid="estop-help">
        {t("estop.help")}
      </span>
      {estop.isError && (
        <p role="alert" className="estop-error" data-testid="estop-error">
          {estop.error.message}
        </p>
      )}
      {estop.isSuccess && !estop.isError && (
        <p role="status" className="estop-ok" data-testid="estop-ok">
          {estop.data.ack.zeroed_at != null
            ? t("estop.zeroed")
            : estop.data.ack.latched
              ? t("estop.latched")
              : t("estop.sent")}
        </p>
      )}
    </div>
  );
}
