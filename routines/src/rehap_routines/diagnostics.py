"""Errors of the routine language: where (file, line, column) and what."""

from __future__ import annotations

from dataclasses import dataclass

#: More than this many diagnostics in one file are counted, not printed.
MAX_REPORTED = 100


@dataclass(frozen=True, order=True)
class Diagnostic:
    line: int
    column: int
    message: str
    filename: str = "<routine>"

    def __str__(self) -> str:
        return f"{self.filename}:{self.line}:{self.column}: {self.message}"


class RoutineError(ValueError):
    """A routine that cannot run. Carries every diagnostic found, sorted by place."""

    def __init__(self, diagnostics: list[Diagnostic]):
        self.diagnostics = sorted(diagnostics)
        super().__init__(self.report())

    def report(self) -> str:
        shown = [str(d) for d in self.diagnostics[:MAX_REPORTED]]
        hidden = len(self.diagnostics) - len(shown)
        if hidden > 0:
            shown.append(f"... and {hidden} more errors")
        return "\n".join(shown)


class DiagnosticSink:
    """Collects diagnostics for one file; one per (line, column) place."""

    def __init__(self, filename: str):
        self.filename = filename
        self._by_place: dict[tuple[int, int], Diagnostic] = {}

    def error(self, line: int, column: int, message: str) -> None:
        self._by_place.setdefault((line, column), Diagnostic(line, column, message, self.filename))

    def __bool__(self) -> bool:
        return bool(self._by_place)

    def raise_if_any(self) -> None:
        if self._by_place:
            raise RoutineError(list(self._by_place.values()))
