// The routine library: open in the editor, duplicate, new.
import { get, post } from "../api";
import { h } from "../dom";
import { t, fmtSeconds } from "../i18n";
import { canDrive } from "../session";
import { toast } from "../toast";

export async function duplicateRoutine(routine: { name: string; description?: string; latest: { text: string } }): Promise<any> {
  const taken = new Set((await get<any[]>("/api/routines")).map((r) => r.name));
  let name = `${routine.name} ${t("copy_suffix")}`;
  for (let n = 2; taken.has(name); n++) name = `${routine.name} ${t("copy_suffix")} ${n}`;
  const copy = await post<any>("/api/routines", { name, description: routine.description ?? "", text: routine.latest.text });
  toast(t("duplicated", { name }), "ok");
  return copy;
}

export async function routinesPage(main: HTMLElement): Promise<void> {
  main.append(h("div", { class: "page-head" }, h("h1", {}, t("routines_title")),
    canDrive() ? h("a", { class: "button primary", href: "#/editor" }, t("new_routine")) : null));
  const routines = await get<any[]>("/api/routines");
  main.append(h("div", { class: "card" }, h("table", { class: "table", id: "routines-table" },
    h("thead", {}, h("tr", {}, h("th", {}, t("name")), h("th", {}, t("version")), h("th", {}, t("duration")),
      h("th", {}, t("segments")), h("th", {}, t("actions")))),
    h("tbody", {}, ...routines.map((r) => h("tr", {},
      h("td", {}, h("a", { href: `#/editor/${r.id}` }, r.name), r.description ? h("div", { class: "muted small" }, r.description) : null),
      h("td", {}, r.latest_version), h("td", {}, fmtSeconds(r.latest.duration_s)), h("td", {}, r.latest.segments),
      h("td", { class: "actions" }, h("a", { class: "button", href: `#/editor/${r.id}` }, t("open")),
        canDrive() ? h("button", { onclick: async () => { const c = await duplicateRoutine(r); location.hash = `#/editor/${c.id}`; } },
                       t("duplicate")) : null)))))));
}
