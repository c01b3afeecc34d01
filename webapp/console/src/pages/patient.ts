// A patient's profile (limits, link lengths) and history: the range of motion
// reached per session (each run's /report) on a uPlot, and discomfort reports.
import { get, post, put, ApiError } from "../api";
import { h } from "../dom";
import { t, fmtDate, stateName } from "../i18n";
import { historyPlot } from "../plot";
import { canDrive, selectPatient } from "../session";
import { toast } from "../toast";

const BLANK = { name: "", identifier: "", height_m: 1.7, weight_kg: 70, side: "left", notes: "",
                limits: { femur: { min_deg: 0, max_deg: 60, max_speed_deg_s: 10 }, tibia: { min_deg: 0, max_deg: 90, max_speed_deg_s: 10 } } };

export async function patientPage(main: HTMLElement, [id]: string[]): Promise<() => void> {
  const isNew = id === "new";
  const patient = isNew ? structuredClone(BLANK) : await get<any>(`/api/patients/${id}`);
  const editable = canDrive();
  const field = (key: string, label: string, type = "text", step?: string) =>
    h("label", {}, label, h("input", { name: key, type, step, value: String(patient[key] ?? ""), disabled: !editable }));
  const limit = (link: string, key: string) =>
    h("td", {}, h("input", { name: `${link}.${key}`, type: "number", step: "0.5", value: String(patient.limits[link][key]),
                             disabled: !editable, "aria-label": `${link} ${key}` }));
  const error = h("p", { class: "form-error", role: "alert" });
  const form = h("form", {
    class: "card patient-form",
    onsubmit: async (e: Event) => {
      e.preventDefault();
      const data = new FormData(form);
      const num = (k: string) => Number(data.get(k));
      const body = {
        name: String(data.get("name")), identifier: String(data.get("identifier") || "") || null,
        height_m: num("height_m"), weight_kg: num("weight_kg"), side: String(data.get("side")), notes: String(data.get("notes") ?? ""),
        limits: Object.fromEntries(["femur", "tibia"].map((l) => [l, { min_deg: num(`${l}.min_deg`), max_deg: num(`${l}.max_deg`),
                                                                         max_speed_deg_s: num(`${l}.max_speed_deg_s`) }])),
      };
      try {
        const saved = isNew ? await post<any>("/api/patients", body) : await put<any>(`/api/patients/${id}`, body);
        toast(t("patient_saved"), "ok");
        if (isNew) location.hash = `#/patients/${saved.id}`; else location.reload();
      } catch (err) {
        const e = err as ApiError;
        error.textContent = t("error", { error: e.message });
      }
    },
  },
    h("div", { class: "form-grid" },
      field("name", t("name")), field("identifier", t("identifier")),
      field("height_m", t("height_m"), "number", "0.01"), field("weight_kg", t("weight_kg"), "number", "0.1"),
      h("label", {}, t("side"), h("select", { name: "side", disabled: !editable },
        h("option", { value: "left", selected: patient.side === "left" }, t("side_left")),
        h("option", { value: "right", selected: patient.side === "right" }, t("side_right"))))),
    h("h2", {}, t("limits")),
    h("table", { class: "table limits" },
      h("thead", {}, h("tr", {}, h("th", {}, t("link")), h("th", {}, t("min_deg")), h("th", {}, t("max_deg")), h("th", {}, t("max_speed")))),
      h("tbody", {}, ...["femur", "tibia"].map((link) => h("tr", {}, h("th", {}, t(link as "femur")),
        limit(link, "min_deg"), limit(link, "max_deg"), limit(link, "max_speed_deg_s"))))),
    h("label", {}, t("notes"), h("textarea", { name: "notes", rows: 2, disabled: !editable }, patient.notes ?? "")),
    !isNew ? h("p", { class: "muted" }, `${t("link_lengths")}: ${t("femur_short")} ${patient.link_lengths_m.femur.toFixed(3)} m · `
                                         + `${t("tibia_short")} ${patient.link_lengths_m.tibia.toFixed(3)} m`) : null,
    !isNew && patient.warnings.length ? h("p", { class: "warning" }, `${t("warnings")}: ${patient.warnings.join("; ")}`) : null,
    editable ? h("button", { type: "submit", class: "primary" }, t("save")) : null,
    error);
  main.append(h("div", { class: "page-head" }, h("h1", {}, isNew ? t("new_patient") : patient.name)),
              h("div", { class: "two-col" }, form, isNew ? h("div") : await history(Number(id))));
  if (!isNew) selectPatient(Number(id));
  return () => destroyPlot?.();
}

let destroyPlot: (() => void) | undefined;

async function history(patientId: number): Promise<HTMLElement> {
  const card = h("div", { class: "card history" }, h("h2", {}, t("history")));
  const runs = (await get<any[]>(`/api/runs?patient_id=${patientId}&limit=30`)).reverse();
  const reports = await Promise.all(runs.map((r) => get<any>(`/api/runs/${r.id}/report`).catch(() => null)));
  const routines = new Map((await get<any[]>("/api/routines")).map((r) => [r.id, r.name]));
  if (!runs.length) card.append(h("p", { class: "muted" }, t("no_runs")));
  else {
    const plotBox = h("div", { class: "plot", id: "history-plot", "aria-label": t("history_plot") });
    card.append(h("h3", {}, t("history_plot")), plotBox);
    const sessions = runs.map((_, i) => i + 1);
    const rom = (link: string) => reports.map((r) => r?.links?.[link]?.max_deg ?? null);
    queueMicrotask(() => { destroyPlot = historyPlot(plotBox, sessions, rom("femur"), rom("tibia")); });
    const range = (r: any, link: string) => r?.links?.[link]?.min_deg == null ? t("none")
      : `${r.links[link].min_deg.toFixed(1)}–${r.links[link].max_deg.toFixed(1)}`;
    card.append(h("table", { class: "table compact" },
      h("thead", {}, h("tr", {}, h("th", {}, "#"), h("th", {}, t("date")), h("th", {}, t("routine")), h("th", {}, t("state")),
        h("th", {}, t("rom_femur")), h("th", {}, t("rom_tibia")))),
      h("tbody", {}, ...runs.map((run, i) => h("tr", {}, h("td", {}, i + 1), h("td", {}, fmtDate(run.created_s)),
        h("td", {}, `${routines.get(run.routine_id) ?? run.routine_id} v${run.routine_version}`), h("td", {}, stateName(run.state)),
        h("td", {}, range(reports[i], "femur")), h("td", {}, range(reports[i], "tibia")))).reverse())));
  }
  const reportsOf = await get<any[]>(`/api/patients/${patientId}/discomfort`);
  card.append(h("h3", {}, t("discomfort_reports")),
    reportsOf.length ? h("ul", { class: "discomfort-list" }, ...reportsOf.map((d) => h("li", {},
      `${fmtDate(d.at_s)} · ${t("at_angles", { a: d.femur_deg?.toFixed(1) ?? "?", b: d.tibia_deg?.toFixed(1) ?? "?" })}`
      + (d.run_id ? ` · run ${d.run_id}` : "")))) : h("p", { class: "muted" }, t("no_discomfort")));
  return card;
}
