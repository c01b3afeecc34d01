// The console's two message catalogues; the language is the user's preference.
import { en, type MessageKey } from "./messages/en";
import { es } from "./messages/es";

export type Language = "en" | "es";
const catalogues: Record<Language, Record<MessageKey, string>> = { en, es };
let current: Language = (localStorage.getItem("rehap_lang") as Language) || "en";

export function language(): Language { return current; }

export function setLanguage(lang: Language): void {
  current = catalogues[lang] ? lang : "en";
  localStorage.setItem("rehap_lang", current);
  document.documentElement.lang = current;
}

export function t(key: MessageKey, params: Record<string, string | number> = {}): string {
  const text = catalogues[current][key] ?? en[key] ?? key;
  return text.replace(/\{(\w+)\}/g, (_, name) => (name in params ? String(params[name]) : `{${name}}`));
}

export function stateName(state: string | null | undefined): string {
  if (!state) return t("none");
  const key = `state.${state}` as MessageKey;
  return key in en ? t(key) : state;
}

export function fmtSeconds(s: number): string {
  if (!isFinite(s)) return t("none");
  if (s < 60) return `${s.toFixed(s < 10 ? 1 : 0)} s`;
  const m = Math.floor(s / 60), r = Math.round(s % 60);
  return `${m}:${String(r).padStart(2, "0")} min`;
}

export function fmtDate(unixS: number): string {
  return new Date(unixS * 1000).toLocaleString(current === "es" ? "es-MX" : "en-GB",
                                              { dateStyle: "short", timeStyle: "short" });
}
