"""Errors of the routine language: where (file, line, column) and what."""

from __future__ import annotations

from dataclasses import dataclass

#: More than this many diagnostics in one file are counted, not kept or printed.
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
    """A routine that cannot run. Carries the diagnostics found, sorted by place,
    and how many there were in all (only the first MAX_REPORTED are kept)."""

    def __init__(self, diagnostics: list[Diagnostic], total: int | None = None):
        self.diagnostics = sorted(diagnostics)
        self.total = max(total or 0, len(self.diagnostics))
        super().__init__(self.report())

    def report(self) -> str:
        lines = [str(d) for d in self.diagnostics]
        hidden = self.total - len(lines)
        if hidden > 0:
            lines.append(f"... and {hidden} more errors")
        return "\n".join(lines)


class DiagnosticSink:
    """Collects diagnostics for one file: one per (line, column) place, the
    first MAX_REPORTED kept, the rest only counted (a huge bad file must not
    cost memory)."""

    def __init__(self, filename: str):
        self.filename = filename
        self._kept: list[Diagnostic] = []
        self._places: set[tuple[int, int]] = set()

    def error(self, line: int, column: int, message: str) -> None:
        if (line, column) in self._places:
            return
        self._places.add((line, column))
        if len(self._kept) < MAX_REPORTED:
            self._kept.append(Diagnostic(line, column, message, self.filename))

    @property
    def count(self) -> int:
        return len(self._places)

    def raise_if_any(self) -> None:
        if self._places:
            raise RoutineError(self._kept, len(self._places))
