// The routine editor (paper §4.1): CodeMirror with line numbers, highlighting
// and errors as you type; save (a new version), open, duplicate; the duration;
// the live plot; and beside it the Run, Capture and Teach panels.
import { EditorState } from "@codemirror/state";
import { EditorView, lineNumbers, keymap, highlightActiveLine, highlightActiveLineGutter, drawSelection } from "@codemirror/view";
import { defaultKeymap, history, historyKeymap, indentWithTab } from "@codemirror/commands";
import { forceLinting } from "@codemirror/lint";
import { get, post, put, ApiError } from "../api";
import { h, clear, option } from "../dom";
import { t, fmtSeconds } from "../i18n";
import { onLive } from "../live";
import { LivePlot } from "../plot";
import { routineHighlighting, routineLinting, type CheckResult } from "../routine-lang";
import { session, canDrive, selectPatient } from "../session";
import { toast } from "../toast";
import { duplicateRoutine } from "./routines";
import { runPanel } from "./run-panel";
import { capturePanel } from "./capture-panel";
import { teachPanel } from "./teach-panel";

export interface EditorContext {
  view: EditorView;
  routine: () => { id: number | null; version: number | null; dirty: boolean; ok: boolean };
  patients: any[];
  patientSelect: HTMLSelectElement;
  appendLine(line: string): void;
  onEdit(listener: () => void): () => void;  // the text changed (typed, opened or appended)
  plot: LivePlot;
}

const NEW_TEXT = "; new routine\n";

export async function editorPage(main: HTMLElement, [id]: string[]): Promise<() => void> {
  const routineId = id ? Number(id) : null;
  const routine = routineId ? await get<any>(`/api/routines/${routineId}`) : null;
  const [routines, patients] = await Promise.all([get<any[]>("/api/routines"), get<any[]>("/api/patients")]);
  let savedText = routine ? routine.latest.text : NEW_TEXT;
  let version: number | null = routine ? routine.latest_version : null;
  let lastCheck: CheckResult | null = null;
  const editListeners = new Set<() => void>();

  const name = h("input", { id: "routine-name", class: "routine-name", value: routine?.name ?? "", placeholder: t("routine_name"),
                            "aria-label": t("routine_name"), disabled: !canDrive() });
  const status = h("span", { id: "editor-status", class: "editor-status" });
  const duration = h("span", { id: "routine-duration", class: "duration" });
  const openSelect = h("select", { id: "open-routine", "aria-label": t("open"),
    onchange: () => { if (openSelect.value) location.hash = `#/editor/${openSelect.value}`; } },
    option("", t("open_routine"), true), ...routines.map((r) => option(String(r.id), r.name)));
  const versionSelect = h("select", { id: "open-version", "aria-label": t("versions"), disabled: !routine,
    onchange: async () => {
      if (!versionSelect.value || !routine) return;
      const v = await get<any>(`/api/routines/${routine.id}/versions/${versionSelect.value}`);
      setText(v.text);
      versionSelect.value = "";
    } }, option("", t("open_version"), true));
  if (routine) for (let v = routine.latest_version; v >= 1; v--) versionSelect.append(option(String(v), `${t("version")} ${v}`));

  const patientSelect = h("select", { id: "patient-select", "aria-label": t("patient"),
    onchange: () => { selectPatient(Number(patientSelect.value) || null); forceLinting(view); } },
    option("", t("choose_patient"), !session.patient),
    ...patients.map((p) => option(String(p.id), `${p.name}${p.identifier ? ` (${p.identifier})` : ""}`, p.id === session.patient)));
  if (session.patient && !patients.some((p) => p.id === session.patient)) selectPatient(null);

  const dirty = () => view.state.doc.toString() !== savedText;
  const showStatus = () => {
    const parts = [version ? t("version_n", { n: version }) : t("not_saved_yet")];
    if (dirty()) parts.push(t("unsaved"));
    if (lastCheck) parts.push(lastCheck.ok ? `✓ ${t("check_ok")}` : `✗ ${t("check_errors", { n: lastCheck.errors.length })}`);
    status.textContent = parts.join(" · ");
    status.classList.toggle("bad", !!lastCheck && !lastCheck.ok);
    duration.textContent = lastCheck?.ok ? `${t("duration")}: ${fmtSeconds(lastCheck.duration_s)}` : "";
    duration.title = lastCheck ? t("checked_against", { what: lastCheck.limits }) : "";
  };

  const view = new EditorView({
    parent: h("div"),
    state: EditorState.create({
      doc: savedText,
      extensions: [
        lineNumbers(), highlightActiveLineGutter(), highlightActiveLine(), drawSelection(), history(),
        keymap.of([indentWithTab, ...defaultKeymap, ...historyKeymap]),
        routineHighlighting,
        routineLinting(() => session.patient, (result) => { lastCheck = result; showStatus(); }),
        EditorView.updateListener.of((u) => {
          if (!u.docChanged) return;
          status.textContent = t("checking");
          showStatus();
          editListeners.forEach((listener) => listener());
        }),
        EditorState.readOnly.of(!canDrive()),
        EditorView.theme({ "&": { height: "100%" }, ".cm-scroller": { fontFamily: "ui-monospace, Menlo, Consolas, monospace" } }),
      ],
    }),
  });
  const setText = (text: string) => view.dispatch({ changes: { from: 0, to: view.state.doc.length, insert: text } });
  (window as any).__rehapEditor = view;  // for the browser tests

  const save = async () => {
    const text = view.state.doc.toString();
    if (!name.value.trim()) { toast(t("name_required"), "error"); name.focus(); return; }
    try {
      const saved = routineId ? await put<any>(`/api/routines/${routineId}`, { name: name.value.trim(), text })
                              : await post<any>("/api/routines", { name: name.value.trim(), text });
      savedText = text;
      version = saved.latest_version;
      toast(`${t("saved")}: ${saved.name} v${saved.latest_version}`, "ok");
      if (!routineId) location.hash = `#/editor/${saved.id}`; else showStatus();
    } catch (error) {
      toast(t("error", { error: (error as ApiError).message }), "error");
    }
  };
  const duplicate = async () => {
    if (!routine) return;
    const copy = await duplicateRoutine({ ...routine, latest: { text: view.state.doc.toString() } });
    location.hash = `#/editor/${copy.id}`;
  };

  const plotBox = h("div", { class: "plot", id: "live-plot" });
  const editorBox = h("div", { class: "cm-box", id: "editor" }, view.dom);
  const toolbar = h("div", { class: "toolbar" }, name,
    h("button", { id: "save-routine", class: "primary", onclick: save, disabled: !canDrive() }, t("save")),
    h("a", { class: "button", href: "#/editor", onclick: () => { if (!routineId) setText(NEW_TEXT); } }, t("new")),
    h("button", { id: "duplicate-routine", onclick: duplicate, disabled: !routine || !canDrive() }, t("duplicate")),
    openSelect, versionSelect);
  const tabs = h("div", { class: "tabs", role: "tablist" });
  const panelBox = h("div", { class: "panel" });
  const aside = h("aside", { class: "side card" }, h("label", { class: "patient-pick" }, t("patient"), patientSelect), tabs, panelBox);
  const grid = h("div", { class: "editor-grid" },
    h("section", { class: "editor-col" }, toolbar, editorBox, h("div", { class: "statusbar" }, status, duration)),
    aside,
    h("div", { class: "card plot-card" }, h("h3", {}, t("live_plot")), plotBox));
  main.append(grid);

  const plot = new LivePlot(plotBox);
  const offLive = onLive((m) => { if (m.topic === "state") plot.push(m); });
  const context: EditorContext = {
    view, patients, patientSelect, plot,
    routine: () => ({ id: routineId, version, dirty: dirty(), ok: !!lastCheck?.ok }),
    appendLine(line: string) {
      const doc = view.state.doc;
      const prefix = doc.length && !doc.sliceString(doc.length - 1) .endsWith("\n") ? "\n" : "";
      view.dispatch({ changes: { from: doc.length, insert: `${prefix}${line}\n` }, scrollIntoView: true });
    },
    onEdit(listener: () => void) {
      editListeners.add(listener);
      return () => { editListeners.delete(listener); };
    },
  };

  let closePanel: (() => void) | void;
  const panels: [string, string, (box: HTMLElement, c: EditorContext) => (() => void) | void][] = [
    ["run", t("tab_run"), runPanel], ["capture", t("tab_capture"), capturePanel], ["teach", t("tab_teach"), teachPanel]];
  const show = (which: string) => {
    if (typeof closePanel === "function") closePanel();
    clear(panelBox);
    for (const button of tabs.children) button.classList.toggle("active", (button as HTMLElement).dataset.tab === which);
    grid.classList.toggle("teaching", which === "teach");  // the 3D view needs the room
    closePanel = panels.find(([k]) => k === which)![2](panelBox, context);
    sessionStorage.setItem("rehap_tab", which);
  };
  for (const [key, label] of panels) {
    tabs.append(h("button", { role: "tab", id: `tab-${key}`, "data-tab": key, onclick: () => show(key) }, label));
  }
  show(sessionStorage.getItem("rehap_tab") ?? "run");
  showStatus();
  const beforeUnload = (e: BeforeUnloadEvent) => { if (dirty()) e.preventDefault(); };
  window.addEventListener("beforeunload", beforeUnload);
  return () => {
    if (typeof closePanel === "function") closePanel();
    offLive();
    plot.destroy();
    view.destroy();
    window.removeEventListener("beforeunload", beforeUnload);
  };
}
