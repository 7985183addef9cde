import type { ControlCommand, SessionStatus } from "../api/client";
import { useControl } from "../api/queries";
import { ErrorMessages } from "./ErrorMessages";

const FITS: Record<Exclude<ControlCommand, "estop">, readonly SessionStatus[]> = {
  pause: ["running"],
  resume: ["paused"],
  stop: ["queued", "starting", "running", "paused", "estopped"],
  reset: ["estopped"],
};

const LABELS: Record<Exclude<ControlCommand, "estop">, string> = {
  pause: "Pause",
  resume: "Resume",
  stop: "Stop",
  reset: "Reset E-stop",
};

export default function ControlBar({ sessionId, status }: { sessionId: number; status: SessionStatus }) {
  const control = useControl(sessionId);
  const commands = Object.keys(FITS) as (keyof typeof FITS)[];
  return (
    <section className="controls" aria-label="Session controls">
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
            {LABELS[cmd]}
          </button>
        ))}
      </div>
      <ErrorMessages error={control.error} testId="control-error" />
    </section>
  );
}
