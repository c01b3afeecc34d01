// Run (paper §4.1): start the saved routine on the selected device for the
// chosen patient; progress bar and time left from /api/live's job records
// (and a poll of /api/runs/{id} in case the socket misses one); hold, resume,
// cancel; the patient's discomfort button. A run is "starting" from the moment
// the webapp records it until the gateway takes it (or, if the gateway never
// answered, until the device is seen again): it can be cancelled, not held.
import { get, post, ApiError } from "../api";
import { h, option } from "../dom";
import { t, fmtSeconds, stateName } from "../i18n";
import { onLive, latest } from "../live";
import { session, canDrive } from "../session";
import { toast } from "../toast";
import type { EditorContext } from "./editor";

const FINAL = new Set(["completed", "cancelled", "failed", "interrupted"]);

export function runPanel(box: HTMLElement, context: EditorContext): () => void {
  const device = session.device;
  const controller = h("select", { id: "run-controller", "aria-label": t("controller") },
    option("rehap", "rehap", true), option("paper", "paper"));
  const sensitivity = h("input", { id: "run-sensitivity", type: "number", min: "0", max: "1", step: "0.1", value: "0.5" });
  const start = h("button", { id: "run-start", class: "primary big", disabled: !canDrive() || !device },
    t("start_run", { device: device ?? "…" }));
  const bar = h("div", { class: "progress-fill" });
  const progress = h("div", { class: "progress", id: "run-progress", role: "progressbar", "aria-valuemin": "0",
                              "aria-valuemax": "100", "aria-valuenow": "0" }, bar);
  const percent = h("span", { id: "run-percent", class: "percent" }, "0 %");
  const left = h("span", { id: "run-left" }, "");
  const state = h("p", { id: "run-state", class: "run-state" }, t("no_run"));
  const note = h("p", { id: "run-note", class: "muted small" });
  const hold = h("button", { id: "run-hold", disabled: true }, t("hold"));
  const resume = h("button", { id: "run-resume", disabled: true }, t("resume"));
  const cancel = h("button", { id: "run-cancel", disabled: true }, t("cancel"));
  const discomfort = h("button", { id: "run-discomfort", class: "discomfort big", title: t("discomfort_title"), disabled: !device },
    t("discomfort"));
  box.append(
    h("div", { class: "form-grid narrow" },
      h("label", {}, t("controller"), controller),
      h("label", {}, t("resistance"), sensitivity)),
    start, h("div", { class: "progress-row" }, progress, percent), h("div", { class: "muted" }, left), state, note,
    h("div", { class: "button-row" }, hold, resume, cancel), discomfort);

  let run: any = null;
  let poll: number | undefined;

  const show = (s: { state: string; progress: number; remaining_s?: number | null }) => {
    // a slow answer (e.g. the cancel POST's) must not undo a final state the live socket already gave
    if (run && FINAL.has(state.dataset.state ?? "") && state.dataset.run === String(run.id) && !FINAL.has(s.state)) return;
    if (run) state.dataset.run = String(run.id);
    const pct = Math.round(Math.min(1, Math.max(0, s.progress)) * 100);
    bar.style.width = `${pct}%`;
    progress.setAttribute("aria-valuenow", String(pct));
    percent.textContent = `${pct} %`;
    left.textContent = s.remaining_s != null && !FINAL.has(s.state) ? t("time_left", { t: fmtSeconds(s.remaining_s) }) : "";
    state.textContent = run ? t("run_state", { id: run.id, state: stateName(s.state) }) : t("no_run");
    state.dataset.state = s.state;
    note.textContent = run && s.state === "starting" ? t("run_starting") : "";
    const active = !!run && !FINAL.has(s.state);
    hold.disabled = !active || s.state !== "running" || !canDrive();
    resume.disabled = !active || s.state !== "held" || !canDrive();
    cancel.disabled = !active || !canDrive();
    start.disabled = active || !canDrive() || !device;
    progress.classList.toggle("done", s.state === "completed");
    if (!active) window.clearInterval(poll);
  };

  const attach = (r: any) => {
    run = r;
    context.plot.clear();
    show({ state: r.state, progress: r.progress, remaining_s: r.planned_s * (1 - r.progress) });
    window.clearInterval(poll);
    poll = window.setInterval(async () => {
      try {
        const fresh = await get<any>(`/api/runs/${run.id}`);
        if (FINAL.has(fresh.state) || !latest.job || latest.job.job_id !== run.job_id) {
          run = fresh;
          show({ state: fresh.state, progress: fresh.progress, remaining_s: fresh.planned_s * (1 - fresh.progress) });
        }
      } catch { /* the next poll */ }
    }, 1000);
  };

  const off = onLive((m) => {
    if (m.topic === "job" && run && m.job_id === run.job_id) show(m as any);
  });

  start.onclick = async () => {
    const r = context.routine();
    if (!device) return toast(t("need_device"), "error");
    if (!session.patient) return toast(t("need_patient"), "error");
    if (!r.id || r.dirty) return toast(t("save_before_run"), "error");
    if (!r.ok) {  // the check as you type may not have answered yet: ask now
      const check = await post<any>("/api/routines/check", { text: context.view.state.doc.toString(), patient_id: session.patient });
      if (!check.ok) return toast(t("fix_before_run"), "error");
    }
    start.disabled = true;
    try {
      attach(await post<any>(`/api/devices/${encodeURIComponent(device)}/runs`, {
        routine_id: r.id, version: r.version, patient_id: session.patient, controller: controller.value,
        resistance_sensitivity: Math.min(1, Math.max(0, Number(sensitivity.value) || 0)) }));
    } catch (error) {
      start.disabled = false;
      toast(t("error", { error: (error as ApiError).message }), "error");
      const runId = (error as ApiError).body?.run_id;  // no answer from the gateway: the run is on record
      if (runId) get<any>(`/api/runs/${runId}`).then(attach).catch(() => {});
    }
  };
  const control = (verb: string) => async () => {
    if (!run) return;
    try {
      const fresh = await post<any>(`/api/runs/${run.id}/${verb}`);
      run = fresh;
      show({ state: fresh.state, progress: fresh.progress, remaining_s: latest.job?.remaining_s });
    } catch (error) { toast(t("error", { error: (error as ApiError).message }), "error"); }
  };
  hold.onclick = control("hold");
  resume.onclick = control("resume");
  cancel.onclick = control("cancel");
  discomfort.onclick = async () => {
    if (!device) return;
    try {
      const reply = run && !FINAL.has(run.state) ? await post<any>(`/api/runs/${run.id}/discomfort`)
                                                 : await post<any>(`/api/devices/${encodeURIComponent(device)}/discomfort`);
      toast(t("discomfort_sent", { a: reply.femur_deg?.toFixed(1) ?? "?", b: reply.tibia_deg?.toFixed(1) ?? "?" }), "info");
    } catch (error) { toast(t("error", { error: (error as ApiError).message }), "error"); }
  };

  if (device) {  // a run already going (or still starting) on this device, e.g. after a reload
    get<any[]>(`/api/runs?device_id=${encodeURIComponent(device)}&limit=1`).then((runs) => {
      if (runs.length && !FINAL.has(runs[0].state) && !run) attach(runs[0]);
    }).catch(() => {});
  }
  return () => { off(); window.clearInterval(poll); };
}
