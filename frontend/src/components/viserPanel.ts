// viser 1.1.1 cannot remove its control panel (scene tree, dev settings, the websocket
// URL), only collapse it. The embedded views are on this origin (proxied), so whenever
// the page shows its panel (the server may place it again after connecting) we press
// viser's own collapse control, for the first half minute.
import { useEffect, type RefObject } from "react";

const COLLAPSE = '[aria-label="Collapse panel area"], [aria-label="Minimize panel"]';

/** Keep the viser panel of the iframe `ref` collapsed (data-panel="collapsed" once it is). */
export function useCollapsedViserPanel(ref: RefObject<HTMLIFrameElement | null>, key: string): void {
  useEffect(() => {
    const frame = ref.current;
    if (!frame) return;
    frame.dataset.panel = "open";
    let tries = 0;
    const id = window.setInterval(() => {
      tries += 1;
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
      } else if (frame.dataset.panel === "collapsing") {
        frame.dataset.panel = "collapsed";
      }
      if (tries > 60) window.clearInterval(id);
    }, 500);
    return () => window.clearInterval(id);
  }, [ref, key]);
}
