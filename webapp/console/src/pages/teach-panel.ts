// Teach mode's place (paper §4.2): the viser view is served at /teach/ by its
// own module (webapp/src/rehap_webapp/teach/); this panel only embeds it.
import { h } from "../dom";
import { t } from "../i18n";
import type { EditorContext } from "./editor";

export function teachPanel(box: HTMLElement, _context: EditorContext): void {
  box.append(h("p", { class: "muted" }, t("teach_intro")));
  const slot = h("div", { class: "teach-slot", id: "teach-slot" });
  box.append(slot, h("p", {}, h("a", { href: "/teach/", target: "_blank", rel: "noopener" }, t("teach_open_tab"))));
  fetch("/teach/", { method: "GET", credentials: "same-origin" }).then((reply) => {
    if (!reply.ok) { slot.append(h("p", { class: "muted" }, t("teach_missing"))); return; }
    slot.append(h("iframe", { src: "/teach/", title: t("tab_teach"), class: "teach-frame" }));
  }).catch(() => slot.append(h("p", { class: "muted" }, t("teach_missing"))));
}
