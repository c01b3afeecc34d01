// Teach mode (paper §4.2): this tab's own teach view (POST /api/teach/session:
// the chosen patient's leg and limits, the editor's routine) drawn by viser in
// a frame (/teach/v/<view>/, same origin, behind the login). Dragging the leg
// there and pressing Enter, or "Add position", appends a `t` line whose
// duration keeps within the patient's speed limits; the lines come back by a
// long poll and go into the editor. Enter works with the focus on the page or
// inside the frame (its window is ours: same origin), but never while typing.
import { post, ApiError } from "../api";
import { h, option } from "../dom";
import { t } from "../i18n";
import { session, canDrive } from "../session";
import { toast } from "../toast";
import type { EditorContext } from "./editor";

const VIEW_KEY = "rehap_teach_view";  // per tab (sessionStorage): a reload keeps its view
const POLL_WAIT_S = 20;
const ROUTINE_DEBOUNCE_MS = 600;
const SPEEDS = ["1", "2", "5", "10"];

/** Enter means "add" unless it is typing or pressing something that handles Enter itself. */
export function isTeachEnter(e: KeyboardEvent): boolean {
  if (e.key !== "Enter" || e.repeat || e.isComposing || e.altKey || e.ctrlKey || e.metaKey || e.shiftKey) return false;
  const target = e.target as HTMLElement | null;
  if (!target || typeof target.closest !== "function") return true;
  return !target.closest("input, textarea, select, button, a[href], [contenteditable=''], [contenteditable='true'], .cm-editor");
}

export function teachPanel(box: HTMLElement, context: EditorContext): () => void {
  box.append(h("p", { class: "muted" }, t("teach_intro")));
  if (!session.patient || !canDrive()) {
    box.append(h("p", { class: "warning", id: "teach-needs" }, t("teach_needs")));
    return () => {};
  }
  let view: string | null = sessionStorage.getItem(VIEW_KEY);
  let after = 0;
  let closed = false;
  let poller: AbortController | null = null;
  let routineTimer: number | undefined;

  const status = h("p", { id: "teach-status", class: "muted" }, t("teach_loading"));
  const slot = h("div", { class: "teach-slot", id: "teach-slot" });
  const add = h("button", { id: "teach-add", class: "primary big", disabled: true, title: t("teach_add_title") }, t("teach_add"));
  const speed = h("select", { id: "teach-speed", "aria-label": t("teach_speed") },
    ...SPEEDS.map((s) => option(s, `${s}×`, s === "1")));
  const replay = h("button", { id: "teach-replay", disabled: true }, t("teach_replay"));
  const stop = h("button", { id: "teach-stop", disabled: true }, t("teach_stop"));
  const openTab = h("a", { id: "teach-open-tab", target: "_blank", rel: "noopener", hidden: true }, t("teach_open_tab"));
  box.append(add, h("div", { class: "teach-row" }, h("label", { class: "inline" }, t("teach_speed"), speed), replay, stop),
             status, slot, h("p", {}, openTab));

  const fail = (error: unknown) => toast(t("error", { error: (error as ApiError).message ?? String(error) }), "error");

  async function open(): Promise<void> {
    const body = { patient_id: session.patient, routine_text: context.view.state.doc.toString(),
                   device_id: session.device ?? undefined };
    let state: any;
    try {
      state = await post<any>("/api/teach/session", view ? { ...body, view } : body);
    } catch (error) {
      if (!(error instanceof ApiError) || error.status !== 404 || !view) throw error;
      state = await post<any>("/api/teach/session", body);  // the old view went (evicted, or another user)
    }
    if (closed) return;
    const fresh = state.view !== view;
    view = state.view;
    sessionStorage.setItem(VIEW_KEY, state.view);
    after = state.last_seq;
    status.textContent = t("teach_ready", { patient: state.patient_name });
    status.dataset.view = state.view;
    openTab.setAttribute("href", state.url);
    openTab.hidden = false;
    add.disabled = replay.disabled = stop.disabled = false;
    if (fresh || !slot.firstChild) showFrame(state.url);
    poll();
  }

  function showFrame(url: string): void {
    slot.replaceChildren();
    const frame = h("iframe", { src: url, title: t("tab_teach"), class: "teach-frame", id: "teach-frame" });
    // the frame's window is same-origin: Enter there (canvas or panel) is heard here too
    frame.addEventListener("load", () => {
      try { frame.contentWindow?.addEventListener("keydown", onKey, true); } catch { /* not ours: no Enter there */ }
    });
    slot.append(frame);
  }

  async function poll(): Promise<void> {
    poller?.abort();
    const mine = (poller = new AbortController());
    while (!closed && poller === mine && view) {
      try {
        const reply = await fetch(`/api/teach/lines?view=${encodeURIComponent(view)}&after=${after}&wait_s=${POLL_WAIT_S}`,
                                  { credentials: "same-origin", signal: mine.signal });
        const data = reply.ok ? await reply.json() : null;
        if (!data || data.closed) {  // the view went (evicted): open a new one, which polls again
          if (reply.status === 404 || data?.closed) { view = null; sessionStorage.removeItem(VIEW_KEY); await open(); }
          return;
        }
        for (const line of data.lines) {
          after = Math.max(after, line.seq);
          context.appendLine(line.text);
          status.textContent = t("teach_added", { line: line.text });
        }
      } catch (error) {
        if ((error as Error).name === "AbortError") return;
        await new Promise((r) => window.setTimeout(r, 2000));  // the server went away a moment: try again
      }
    }
  }

  async function addPosition(): Promise<void> {
    if (!view || add.disabled) return;
    try {
      await post<any>("/api/teach/add", { view });  // the line itself comes back through the poll
    } catch (error) { fail(error); }
  }

  function onKey(e: KeyboardEvent): void {
    if (!isTeachEnter(e)) return;
    e.preventDefault();
    addPosition();
  }

  const onPatient = () => {
    if (!session.patient) return;
    open().catch(fail);
  };
  const onEdit = () => {
    window.clearTimeout(routineTimer);
    routineTimer = window.setTimeout(() => {
      // with the newest taught line the text has: a late post must not move where the next one starts
      if (view) post("/api/teach/routine", { view, routine_text: context.view.state.doc.toString(), taught_through: after })
        .catch(() => {});
    }, ROUTINE_DEBOUNCE_MS);
  };
  add.onclick = () => addPosition();
  replay.onclick = async () => {
    if (!view) return;
    try {
      await post("/api/teach/replay", { view, speed: Number(speed.value), routine_text: context.view.state.doc.toString(),
                                        taught_through: after });
    } catch (error) { fail(error); }
  };
  stop.onclick = () => { if (view) post("/api/teach/replay/stop", { view }).catch(fail); };
  window.addEventListener("keydown", onKey);
  context.patientSelect.addEventListener("change", onPatient);
  const offEdit = context.onEdit(onEdit);
  open().catch((error) => { status.textContent = t("teach_missing"); fail(error); });

  return () => {
    closed = true;
    poller?.abort();
    window.clearTimeout(routineTimer);
    window.removeEventListener("keydown", onKey);
    context.patientSelect.removeEventListener("change", onPatient);
    offEdit();
  };
}
