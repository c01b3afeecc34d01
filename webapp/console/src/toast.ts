// Short notices at the bottom of the page.
import { h } from "./dom";

export function toast(text: string, kind: "info" | "error" | "ok" = "info"): void {
  const box = document.getElementById("toasts");
  if (!box) return;
  const item = h("div", { class: `toast toast-${kind}`, role: "status" }, text);
  box.append(item);
  window.setTimeout(() => item.remove(), kind === "error" ? 8000 : 4000);
}
