// The routine language (routines/LANGUAGE.md) for CodeMirror: highlighting by a
// StreamLanguage and errors as you type from POST /api/routines/check.
import { StreamLanguage, HighlightStyle, syntaxHighlighting } from "@codemirror/language";
import { linter, lintGutter, type Diagnostic } from "@codemirror/lint";
import { tags } from "@lezer/highlight";
import type { Text } from "@codemirror/state";
import { post, type CheckError } from "./api";

const NUMBER = /^[+-]?(\d+(\.\d*)?|\.\d+)/;

export const routineLanguage = StreamLanguage.define<{ afterT: boolean }>({
  name: "rehap",
  startState: () => ({ afterT: false }),
  token(stream, state) {
    if (stream.sol()) state.afterT = false;
    if (stream.eatSpace()) return null;
    if (stream.peek() === ";") { stream.skipToEnd(); return "comment"; }
    if (stream.match(/^(repeat|end)\b/i)) return "controlKeyword";
    if (stream.match(NUMBER)) return "number";
    const ch = stream.next()!.toLowerCase();
    if (ch === "t" || ch === "d") { state.afterT = ch === "t"; return "keyword"; }
    if (ch === "a") return "atom";          // femur, blue like its plot line
    if (ch === "b") return "variableName";  // tibia, green
    return "invalid";
  },
  languageData: { commentTokens: { line: ";" } },
});

const style = HighlightStyle.define([
  { tag: tags.controlKeyword, color: "#9333ea", fontWeight: "bold" },
  { tag: tags.keyword, color: "#b45309", fontWeight: "bold" },
  { tag: tags.atom, color: "#2563eb", fontWeight: "bold" },
  { tag: tags.variableName, color: "#059669", fontWeight: "bold" },
  { tag: tags.number, color: "#111827" },
  { tag: tags.comment, color: "#6b7280", fontStyle: "italic" },
  { tag: tags.invalid, color: "#dc2626", textDecoration: "underline wavy" },
]);

export interface CheckResult { ok: boolean; errors: CheckError[]; segments: number; duration_s: number; limits: string }

function diagnostic(doc: Text, e: CheckError): Diagnostic {
  const line = doc.line(Math.min(Math.max(e.line, 1), doc.lines));
  const from = Math.min(line.from + Math.max(e.col - 1, 0), line.to);
  const rest = doc.sliceString(from, line.to);
  const word = rest.match(/^\S+/);
  return { from, to: word ? from + word[0].length : line.to, severity: "error", message: e.message };
}

/** Lints by the server's check (debounced by ``delay``); ``onResult`` gets every answer. */
export function routineLinting(patientId: () => number | null, onResult: (r: CheckResult | null, error?: string) => void) {
  return [
    lintGutter(),
    linter(async (view) => {
      const text = view.state.doc.toString();
      try {
        const result = await post<CheckResult>("/api/routines/check", { text, patient_id: patientId() ?? undefined });
        onResult(result);
        return result.errors.map((e) => diagnostic(view.state.doc, e));
      } catch (error) {
        onResult(null, String((error as Error).message));
        return [];
      }
    }, { delay: 350 }),
  ];
}

export const routineHighlighting = [routineLanguage, syntaxHighlighting(style)];
