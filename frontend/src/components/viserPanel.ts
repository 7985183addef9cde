// viser 1.1.1 cannot remove its control panel (scene tree, dev settings, the websocket
// URL), only collapse it. The embedded views are on this origin (proxied), so whenever
// the page shows its panel we press viser's own collapse control, until it has stayed
// collapsed for 10 s (the server may place it again after connecting); after that the
// user may open it.
import { useEffect, type RefObject } from "react";

const COLLAPSE = '[aria-label="Collapse panel area"], [aria-label="Minimize panel"]';

/** Keep the viser panel of the iframe `ref` collapsed (data-panel="collapsed" once it is). */
export function useCollapsedViserPanel(ref: RefObject<HTMLIFrameElement | null>, key: string): void {
  useEffect(() => {
    const frame = ref.current;
    if (!frame) return;
    frame.dataset.panel = "open";
    frame.dataset.panelWatch = "on";
    let quiet = 0; // checks in a row with the panel collapsed
    const id = window.setInterval(() => {
      let doc: Document | null = null;
      try {
        doc = frame.contentDocument;
      } catch {
        doc = null; // not same-origin: nothing to do
      }
      const button = doc?.querySelector<HTMLElement>(COLLAPSE);
      if (button) {
        button.click();
        frame.dataset.panel = "collapsing";
        quiet = 0;
      } else if (frame.dataset.panel !== "open") {
        frame.dataset.panel = "collapsed";
        quiet += 1;
        if (quiet >= 20) {
          frame.dataset.panelWatch = "done"; // the user may open it from now on
          window.clearInterval(id);
        }
      }
    }, 500);
    return () => window.clearInterval(id);
  }, [ref, key]);
}
