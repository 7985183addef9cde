import { useRef } from "react";
import { useTranslation } from "react-i18next";
import type { SessionRead } from "../api/client";
import { useCollapsedViserPanel } from "./viserPanel";

const VIEWABLE = new Set(["running", "paused", "estopped"]);

export default function ViewerFrame({ session }: { session: SessionRead }) {
  const { t } = useTranslation();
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
          title={t("viewer.title", { id: session.id })}
          data-testid="viewer-frame"
        />
      </div>
    );
  }
  return (
    <div className="viewer viewer-empty" data-testid="viewer-placeholder">
      <p>
        {session.status === "queued"
          ? t("viewer.waiting")
          : VIEWABLE.has(session.status)
            ? t("viewer.starting")
            : t("viewer.over")}
      </p>
    </div>
  );
}
