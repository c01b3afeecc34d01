// Capture mode (paper §4.3): a slider per link moves the real device through
// the gateway's jog. Hold-to-run: jogs and keep-alives are sent only while a
// slider is held (pointer or key down); letting go, hiding the page or losing
// the live socket stops them, and the gateway's 500 ms dead-man holds the leg.
// "Record" writes the measured pose into the editor as a `t` line whose
// duration the server computes from the patient's speed limits.
import { post, ApiError } from "../api";
import { h } from "../dom";
import { t } from "../i18n";
import { onLive, onLiveStatus, latest } from "../live";
import { session, canDrive } from "../session";
import { toast } from "../toast";
import type { EditorContext } from "./editor";

const KEEPALIVE_MS = 150;
type Link = "femur" | "tibia";

export function capturePanel(box: HTMLElement, context: EditorContext): () => void {
  const device = session.device;
  const patient = context.patients.find((p) => p.id === session.patient);
  box.append(h("p", { class: "muted" }, t("capture_intro")));
  if (!device || !patient || !canDrive()) {
    box.append(h("p", { class: "warning", id: "capture-needs" }, t("capture_needs")));
    return () => {};
  }
  const base = `/api/devices/${encodeURIComponent(device)}`;
  let held: Link | null = null;
  let keepalive: number | undefined;
  let sending = false;
  let keeping = false;
  let pending: { link: Link; value: number } | null = null;
  let lastPose: { femur_deg: number; tibia_deg: number } | null = null;
  const holdState = h("span", { id: "capture-state", class: "badge state-held" }, t("capture_released"));

  const sliders = {} as Record<Link, HTMLInputElement>;
  const readouts = {} as Record<Link, HTMLElement>;
  const rows = (["femur", "tibia"] as Link[]).map((link) => {
    const limits = patient.limits[link];
    const slider = h("input", { type: "range", id: `capture-${link}`, class: `slider slider-${link}`, min: String(limits.min_deg),
                                max: String(limits.max_deg), step: "0.5", value: String(limits.min_deg), "aria-label": t(link) });
    sliders[link] = slider;
    readouts[link] = h("span", { class: "readout", id: `capture-${link}-readout` });
    slider.addEventListener("pointerdown", () => begin(link));
    slider.addEventListener("keydown", (e) => { if (e.key.startsWith("Arrow") || e.key === "PageUp" || e.key === "PageDown") begin(link); });
    for (const name of ["keyup", "blur"]) slider.addEventListener(name, end);
    slider.addEventListener("input", () => { if (held === link) jog(link, Number(slider.value)); });
    return h("div", { class: "capture-row" }, h("label", { for: slider.id }, t(link)), slider, readouts[link]);
  });
  const record = h("button", { id: "capture-record", class: "primary big" }, t("record"));
  box.append(h("div", { class: "capture-head" }, holdState), ...rows, record);

  function setHeld(link: Link | null): void {
    held = link;
    holdState.textContent = link ? t("capture_held") : t("capture_released");
    holdState.className = `badge ${link ? "state-running" : "state-held"}`;
  }

  function begin(link: Link): void {
    if (held === link) return;
    end();
    setHeld(link);
    jog(link, Number(sliders[link].value));
    keepalive = window.setInterval(async () => {
      if (!held || sending || keeping) return;  // a jog or a keep-alive in flight counts as one
      keeping = true;
      try { await post(`${base}/jog/keepalive`); } catch (error) { refused(error); } finally { keeping = false; }
    }, KEEPALIVE_MS);
  }

  function end(): void {
    window.clearInterval(keepalive);
    keepalive = undefined;
    pending = null;
    if (held) setHeld(null);
  }

  function refused(error: unknown): void {
    end();
    toast(t("error", { error: (error as ApiError).message }), "error");
  }

  async function jog(link: Link, value: number): Promise<void> {
    if (sending) { pending = { link, value }; return; }
    sending = true;
    try {
      await post(`${base}/jog`, { patient_id: patient.id, [`${link}_deg`]: value });
    } catch (error) {
      refused(error);
    } finally {
      sending = false;
    }
    const next = pending;
    pending = null;
    if (next && held === next.link) jog(next.link, next.value);
  }

  const showState = (m: any) => {
    for (const link of ["femur", "tibia"] as Link[]) {
      const measured = m[link].position_deg as number;
      readouts[link].textContent = `${measured.toFixed(1)}°` + (held === link ? ` → ${Number(sliders[link].value).toFixed(1)}°` : "");
      if (held !== link) sliders[link].value = String(measured);
    }
    if (!lastPose) lastPose = { femur_deg: m.femur.position_deg, tibia_deg: m.tibia.position_deg };
  };
  if (latest.state) showState(latest.state);
  const offLive = onLive((m) => { if (m.topic === "state") showState(m); });
  const offStatus = onLiveStatus((open) => { if (!open) end(); });
  const hidden = () => { if (document.visibilityState !== "visible") end(); };
  document.addEventListener("visibilitychange", hidden);
  window.addEventListener("pagehide", end);
  window.addEventListener("blur", end);
  window.addEventListener("pointerup", end);  // wherever the finger or mouse is let go
  window.addEventListener("pointercancel", end);

  record.onclick = async () => {
    const state = latest.state;
    if (!state) return;
    const to = { femur_deg: state.femur.position_deg, tibia_deg: state.tibia.position_deg };
    try {
      const reply = await post<any>("/api/capture/line", { patient_id: patient.id, from: lastPose ?? to, to });
      context.appendLine(reply.line);
      lastPose = { femur_deg: reply.femur_deg, tibia_deg: reply.tibia_deg };
      toast(t("recorded", { line: reply.line }), "ok");
    } catch (error) { toast(t("error", { error: (error as ApiError).message }), "error"); }
  };

  return () => {
    end();
    offLive(); offStatus();
    document.removeEventListener("visibilitychange", hidden);
    window.removeEventListener("pagehide", end);
    window.removeEventListener("blur", end);
    window.removeEventListener("pointerup", end);
    window.removeEventListener("pointercancel", end);
  };
}
