// Devices: presence and state from /api/devices (and /api/live for the selected one).
import { get } from "../api";
import { h, clear } from "../dom";
import { t, stateName, fmtDate } from "../i18n";
import { session, selectDevice } from "../session";
import { api } from "../api";
import { toast } from "../toast";

export async function devicesPage(main: HTMLElement): Promise<() => void> {
  main.append(h("div", { class: "page-head" }, h("h1", {}, t("devices_title"))));
  const grid = h("div", { class: "device-grid", id: "device-grid" });
  main.append(grid);
  const draw = async () => {
    const devices = await get<any[]>("/api/devices");
    clear(grid);
    if (!devices.length) grid.append(h("p", { class: "card muted" }, t("no_devices")));
    for (const d of devices) {
      const selected = d.id === session.device;
      grid.append(h("div", { class: `card device ${selected ? "selected" : ""}`, "data-device": d.id },
        h("h2", {}, d.id, " ", h("span", { class: `badge state-${d.present ? d.state : "absent"}` },
          d.present ? stateName(d.state) : t("absent"))),
        h("dl", {},
          h("dt", {}, t("angles")), h("dd", {}, d.femur_deg == null ? t("none")
            : `${t("femur_short")} ${d.femur_deg.toFixed(1)}° · ${t("tibia_short")} ${d.tibia_deg.toFixed(1)}°`),
          h("dt", {}, t("fault")), h("dd", {}, d.fault ? `${d.fault.name}: ${d.fault.summary}` : t("none")),
          h("dt", {}, t("job")), h("dd", {}, d.job ? `${d.job.job_id} · ${stateName(d.job.state)} · ${Math.round(d.job.progress * 100)} %` : t("none")),
          h("dt", {}, t("last_seen")), h("dd", {}, d.last_seen_s ? fmtDate(d.last_seen_s) : t("none"))),
        h("div", { class: "actions" },
          h("button", { class: selected ? "" : "primary", disabled: selected,
                        onclick: () => { selectDevice(d.id); window.dispatchEvent(new HashChangeEvent("hashchange")); } }, selected ? t("selected") : t("select")),
          h("button", { class: "danger", onclick: async () => {
            try { await api("POST", `/api/devices/${encodeURIComponent(d.id)}/estop`, {}); toast(t("estop_sent", { device: d.id }), "error"); }
            catch (error) { toast(t("estop_failed", { error: (error as Error).message }), "error"); }
            draw();
          } }, t("estop")))));
    }
  };
  await draw();
  const timer = window.setInterval(() => draw().catch(() => {}), 1000);
  return () => window.clearInterval(timer);
}
