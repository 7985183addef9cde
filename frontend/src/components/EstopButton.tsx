import { useControl } from "../api/queries";

/**
 * Emergency stop: fixed on screen, never disabled, no confirmation. It is the
 * first focusable element of the session page, so Tab + Enter/Space reaches it.
 */
export default function EstopButton({ sessionId }: { sessionId: number }) {
  const estop = useControl(sessionId);
  return (
    <div className="estop-dock">
      <button
        type="button"
        className="estop"
        data-testid="estop"
        aria-describedby="estop-help"
        onClick={() => estop.mutate("estop")}
      >
        E-STOP
      </button>
      <span id="estop-help" className="sr-only">
        Emergency stop: halts the robot and stimulation immediately.
      </span>
      {estop.isError && (
        <p role="alert" className="estop-error" data-testid="estop-error">
          {estop.error.message}
        </p>
      )}
      {estop.isSuccess && !estop.isError && (
        <p role="status" className="estop-ok" data-testid="estop-ok">
          {estop.data.ack.zeroed_at != null
            ? "E-stop: every command read back zero"
            : estop.data.ack.latched
              ? "E-stop latched: the session will not move"
              : "E-stop sent"}
        </p>
      )}
    </div>
  );
}
