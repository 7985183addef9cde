import { useTranslation } from "react-i18next";
import type { ControlCommand, SessionStatus } from "../api/client";
import { useControl } from "../api/queries";
import { ErrorMessages } from "./ErrorMessages";

const FITS: Record<Exclude<ControlCommand, "estop">, readonly SessionStatus[]> = {
  pause: ["running"],
  resume: ["paused"],
  stop: ["queued", "starting", "running", "paused", "estopped"],
  reset: ["estopped"],
};


export default function ControlBar({ sessionId, status }: { sessionId: number; status: SessionStatus }) {
  const { t } = useTranslation();
  const control = useControl(sessionId);
  const commands = Object.keys(FITS) as (keyof typeof FITS)[];
  return (
    <section className="controls" aria-label={t("controls.label")}>
      <div className="actions">
        {commands.map((cmd) => (
          <button
            key={cmd}
            type="button"
            className={cmd === "stop" ? "danger-outline" : undefined}
            data-testid={`control-${cmd}`}
            disabled={control.isPending || !FITS[cmd].includes(status)}
            onClick={() => control.mutate(cmd)}
          >
            {t(`controls.${cmd}`)}
          </button>
        ))}
      </div>
      <ErrorMessages error={control.error} testId="control-error" />
    </section>
  );
}
