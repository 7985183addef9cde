import { useRef } from "react";
import type { SessionRead } from "../api/client";
import { useCollapsedViserPanel } from "./viserPanel";

const VIEWABLE = new Set(["running", "paused", "estopped"]);

export default function ViewerFrame({ session }: { session: SessionRead }) {
  const url = session.viewer_url;
  const frame = useRef<HTMLIFrameElement>(null);
  const shown = !!url && VIEWABLE.has(session.status);
  useCollapsedViserPanel(frame, shown ? (url ?? "") : "");
  if (url && shown) {
    return (
      <div className="viewer">
        {/* Keyed on the URL: a restarted session process gets a fresh viewer. */}
        <iframe
          ref={frame}
          key={url}
          src={url}
          title={`3-D view of session ${session.id}`}
          data-testid="viewer-frame"
        />
      </div>
    );
  }
  return (
    <div className="viewer viewer-empty" data-testid="viewer-placeholder">
      <p>
        {session.status === "queued"
          ? "Waiting for a station… the 3-D view appears when the session starts."
          : VIEWABLE.has(session.status)
            ? "3-D view is starting…"
            : "The 3-D view is only available while the session is running."}
      </p>
    </div>
  );
}
