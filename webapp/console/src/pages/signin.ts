// Sign-in: POST /api/auth/login; the CSRF token it returns goes on every write.
import { post, ApiError } from "../api";
import { h } from "../dom";
import { t } from "../i18n";
import { signedIn } from "../main";

export function signinPage(main: HTMLElement): void {
  const user = h("input", { id: "username", name: "username", autocomplete: "username", required: true });
  const pass = h("input", { id: "password", name: "password", type: "password", autocomplete: "current-password", required: true });
  const message = h("p", { class: "form-error", role: "alert" });
  const form = h("form", {
    class: "card signin",
    onsubmit: async (e: Event) => {
      e.preventDefault();
      message.textContent = "";
      try {
        const reply = await post<{ username: string; role: string; csrf_token: string }>("/api/auth/login",
          { username: user.value, password: pass.value });
        await signedIn({ name: reply.username, role: reply.role, via: "session" }, reply.csrf_token);
      } catch (error) {
        message.textContent = t("signin_failed", { error: error instanceof ApiError ? error.message : String(error) });
      }
    },
  },
    h("h1", {}, t("app_name")),
    h("p", { class: "muted" }, t("signin_intro")),
    h("label", {}, t("username"), user),
    h("label", {}, t("password"), pass),
    h("button", { type: "submit", class: "primary", id: "signin-button" }, t("signin_button")),
    message);
  main.append(form);
  user.focus();
}
