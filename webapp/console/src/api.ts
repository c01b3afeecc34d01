// The REST API (webapp/README.md): session cookie + X-CSRF-Token on every write.
export interface CheckError { line: number; col: number; message: string }

export class ApiError extends Error {
  constructor(public status: number, message: string, public body: any) { super(message); }
}

let csrf: string | null = sessionStorage.getItem("rehap_csrf") ?? readCookie("rehap_csrf");
let onUnauthorized: () => void = () => {};

function readCookie(name: string): string | null {
  const found = document.cookie.split("; ").find((c) => c.startsWith(name + "="));
  return found ? decodeURIComponent(found.slice(name.length + 1)) : null;
}

export function setCsrf(token: string | null): void {
  csrf = token;
  if (token) sessionStorage.setItem("rehap_csrf", token); else sessionStorage.removeItem("rehap_csrf");
}

export function whenUnauthorized(callback: () => void): void { onUnauthorized = callback; }

export async function api<T = any>(method: string, path: string, body?: unknown): Promise<T> {
  const headers: Record<string, string> = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (method !== "GET" && csrf) headers["X-CSRF-Token"] = csrf;
  const reply = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body),
                                    credentials: "same-origin" });
  const text = await reply.text();
  let data: any = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = { detail: text }; }
  if (!reply.ok) {
    if (reply.status === 401 && path !== "/api/auth/login") onUnauthorized();
    throw new ApiError(reply.status, (data && data.detail) || `${reply.status} ${reply.statusText}`, data);
  }
  return data as T;
}

export const get = <T = any>(path: string) => api<T>("GET", path);
export const post = <T = any>(path: string, body?: unknown) => api<T>("POST", path, body ?? {});
export const put = <T = any>(path: string, body: unknown) => api<T>("PUT", path, body);
