// Patients: the list; a row opens the profile.
import { get } from "../api";
import { h } from "../dom";
import { t } from "../i18n";
import { canDrive } from "../session";

export async function patientsPage(main: HTMLElement): Promise<void> {
  main.append(h("div", { class: "page-head" }, h("h1", {}, t("patients_title")),
    canDrive() ? h("a", { class: "button primary", href: "#/patients/new" }, t("new_patient")) : null));
  const patients = await get<any[]>("/api/patients");
  const rows = patients.map((p) => h("tr", { onclick: () => { location.hash = `#/patients/${p.id}`; }, class: "clickable" },
    h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.name)),
    h("td", {}, p.identifier ?? t("none")),
    h("td", {}, p.height_m.toFixed(2)),
    h("td", {}, p.side === "left" ? t("side_left") : t("side_right")),
    h("td", {}, `${p.limits.femur.min_deg}–${p.limits.femur.max_deg}°`),
    h("td", {}, `${p.limits.tibia.min_deg}–${p.limits.tibia.max_deg}°`)));
  main.append(h("div", { class: "card" }, h("table", { class: "table", id: "patients-table" },
    h("thead", {}, h("tr", {}, h("th", {}, t("name")), h("th", {}, t("identifier")), h("th", {}, t("height_m")),
      h("th", {}, t("side")), h("th", {}, t("femur_short")), h("th", {}, t("tibia_short")))),
    h("tbody", {}, ...rows))));
}
