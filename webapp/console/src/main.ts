// The console's shell: header (navigation, device, language, user), the
// e-stop that is on every page while a device is selected, and hash routing
// to one module per page.
import "uplot/dist/uPlot.min.css";
import "./style.css";
import "./perf";
import { api, get, post, put, setCsrf, whenUnauthorized } from "./api";
import { h, clear, option } from "./dom";
import { language, setLanguage, t, stateName, type Language } from "./i18n";
import { follow, isOpen, onLive, onLiveStatus } from "./live";
import { session, selectDevice, refreshDevices, onDeviceChange, type Me } from "./session";
import { toast } from "./toast";
import { signinPage } from "./pages/signin";
import { patientsPage } from "./pages/patients";
import { patientPage } from "./pages/patient";
import { routinesPage } from "./pages/routines";
import { devicesPage } from "./pages/devices";
import { editorPage } from "./pages/editor";

export type Page = (main: HTMLElement, params: string[]) => (() => void) | void | Promise<(() => void) | void>;

const routes: [RegExp, Page, string][] = [
  [/^#\/editor(?:\/(\d+))?$/, editorPage, "editor"],
  [/^#\/patients\/(new|\d+)$/, patientPage, "patients"],
  [/^#\/patients$/, patientsPage, "patients"],
  [/^#\/routines$/, routinesPage, "routines"],
  [/^#\/devices$/, devicesPage, "devices"],
];

const root = document.getElementById("app")!;
let cleanup: (() => void) | void = undefined;
let refreshTimer: number | undefined;
let shellOff: (() => void)[] = [];  // the header's live listeners, dropped at each render

whenUnauthorized(() => { session.me = null; if (location.hash !== "#/signin") location.hash = "#/signin"; });

async function boot(): Promise<void> {
  try {
    session.me = await get<Me>("/api/auth/me");
    const prefs = await get<{ language: Language }>("/api/auth/me/preferences");
    setLanguage(prefs.language);
  } catch {
    session.me = null;
  }
  window.addEventListener("hashchange", render);
  await render();
}

export async function signedIn(me: Me, csrf: string): Promise<void> {
  setCsrf(csrf);
  session.me = me;
  try { setLanguage((await get<{ language: Language }>("/api/auth/me/preferences")).language); } catch { /* default */ }
  if (location.hash === "#/editor") await render(); else location.hash = "#/editor";  // hashchange renders
}

let generation = 0;  // a render superseded by a newer one (e.g. two hash changes) drops its page

async function render(): Promise<void> {
  const mine = ++generation;
  if (typeof cleanup === "function") cleanup();
  cleanup = undefined;
  window.clearInterval(refreshTimer);
  shellOff.forEach((off) => off());
  shellOff = [];
  clear(root);
  document.title = t("app_name");
  if (!session.me) {
    follow(null);
    if (location.hash !== "#/signin") history.replaceState(null, "", "#/signin");
    const main = h("main", { class: "signin-main" });
    root.append(main);
    signinPage(main, []);
    return;
  }
  if (!location.hash || location.hash === "#/signin") history.replaceState(null, "", "#/editor");
  const route = routes.find(([re]) => re.test(location.hash)) ?? routes[0];
  const params = (location.hash.match(route[0]) ?? []).slice(1);
  const main = h("main", { class: `page page-${route[2]}` });
  root.append(header(route[2]), main, estopButton(), h("div", { id: "toasts" }));
  follow(session.device);
  refreshTimer = window.setInterval(() => { refreshDevices().then(updateDeviceSelect).catch(() => {}); }, 3000);
  const close = await route[1](main, params);
  if (mine !== generation) {
    if (typeof close === "function") close();
    return;
  }
  cleanup = close;
}

function updateDeviceSelect(): void {
  const select = document.getElementById("device-select") as HTMLSelectElement | null;
  if (!select) return;
  const ids = session.devices.map((d) => d.id);
  if (session.device && !ids.includes(session.device)) ids.push(session.device);
  const wanted = ["", ...ids].join(",");
  if (select.dataset.ids !== wanted) {
    clear(select);
    select.append(option("", t("no_device"), !session.device));
    ids.forEach((id) => select.append(option(id, id, id === session.device)));
    select.dataset.ids = wanted;
  }
  const device = session.devices.find((d) => d.id === session.device);
  const badge = document.getElementById("device-state");
  if (badge && device) setBadge(badge, device.present ? device.state : "absent");
}

function setBadge(badge: HTMLElement, state: string | null): void {
  badge.textContent = state === "absent" ? t("absent") : stateName(state);
  badge.className = `badge state-${state ?? "none"}`;
}

function header(active: string): HTMLElement {
  const nav = (hash: string, key: Parameters<typeof t>[0], name: string) =>
    h("a", { href: hash, class: active === name ? "active" : "" }, t(key));
  const deviceSelect = h("select", {
    id: "device-select", "aria-label": t("device"),
    onchange: (e: Event) => { selectDevice((e.target as HTMLSelectElement).value || null); render(); },
  });
  const badge = h("span", { id: "device-state", class: "badge" });
  const lang = h("select", {
    id: "language-select", "aria-label": t("language"),
    onchange: async (e: Event) => {
      const value = (e.target as HTMLSelectElement).value as Language;
      setLanguage(value);
      try { await put("/api/auth/me/preferences", { language: value }); } catch (error) { toast(String(error), "error"); }
      render();
    },
  }, option("en", "English", language() === "en"), option("es", "Español", language() === "es"));
  const liveDot = h("span", { class: `live-dot ${isOpen() ? "open" : ""}`, id: "live-dot", title: "live" });
  shellOff.push(onLiveStatus((open) => liveDot.classList.toggle("open", open)));
  shellOff.push(onLive((m) => {
    if (m.topic === "state") setBadge(badge, m.state);
    else if (m.topic === "presence" && !m.present) setBadge(badge, "absent");
  }));
  refreshDevices().then(updateDeviceSelect).catch(() => {});
  const bar = h("header", { class: "topbar" },
    h("a", { class: "brand", href: "#/editor" }, t("app_name")),
    h("nav", {}, nav("#/editor", "nav_editor", "editor"), nav("#/patients", "nav_patients", "patients"),
      nav("#/routines", "nav_routines", "routines"), nav("#/devices", "nav_devices", "devices")),
    h("div", { class: "topbar-right" },
      h("label", { class: "device-pick" }, deviceSelect, badge, liveDot),
      lang,
      h("span", { class: "who" }, `${session.me!.name} · ${session.me!.role}`),
      h("button", { class: "link", onclick: signOut }, t("sign_out"))));
  return bar;
}

async function signOut(): Promise<void> {
  try { await post("/api/auth/logout"); } catch { /* signed out anyway */ }
  setCsrf(null);
  session.me = null;
  location.hash = "#/signin";
  render();
}

function estopButton(): HTMLElement {
  const button = h("button", {
    id: "estop", class: "estop", title: t("estop_title"), hidden: !session.device,
    onclick: async () => {
      const device = session.device;
      if (!device) return;
      try {
        await api("POST", `/api/devices/${encodeURIComponent(device)}/estop`, {});
        toast(t("estop_sent", { device }), "error");
      } catch (error) {
        toast(t("estop_failed", { error: (error as Error).message }), "error");
      }
    },
  }, h("span", { class: "estop-label" }, t("estop")), h("span", { class: "estop-device" }, session.device ?? ""));
  shellOff.push(onDeviceChange(() => { button.hidden = !session.device; follow(session.device); }));
  return button;
}

boot();
