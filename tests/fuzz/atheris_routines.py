"""Coverage-guided fuzzing of the routine language (atheris, libFuzzer's engine).

    .venv/bin/python tests/fuzz/atheris_routines.py -max_total_time=600 [corpus_dir]

Any input, as bytes (decode) or text (parse): either it checks, or it raises
RoutineError whose every diagnostic has a line and a column inside the text;
whatever parses formats to text that parses back to the same routine, and
whatever compiles lasts exactly its segments' total. Anything else is a
crash (libFuzzer writes the input to crash-<sha1>). tests/fuzz/test_atheris.py
runs this for a bounded number of inputs.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports(include=["rehap_routines"]):
    from rehap_routines import RoutineError, check, compile_routine, decode, format_routine, parse
    from rehap_routines.parser import _LINE_BREAK


def _check_diagnostics(error: RoutineError, text: str | None) -> None:
    assert error.diagnostics, "a RoutineError without a diagnostic"
    lines = _LINE_BREAK.split(text) if text is not None else None
    for d in error.diagnostics:
        assert d.line >= 1 and d.column >= 1, d
        if lines is not None and d.line <= len(lines):  # a count limit may point just past the end
            assert d.column <= len(lines[d.line - 1]) + 1, (d, lines[d.line - 1][:80])


def one_input(data: bytes) -> None:
    try:
        text = decode(data)
    except RoutineError as error:
        _check_diagnostics(error, None)
        return
    try:
        routine = parse(text)
    except RoutineError as error:
        _check_diagnostics(error, text.removeprefix("\ufeff"))
        return
    formatted = format_routine(routine)
    assert parse(formatted) == routine, formatted
    try:
        compiled = compile_routine(routine)
    except RoutineError as error:
        _check_diagnostics(error, None)  # compile errors point at the statement, not always inside `text`
        return
    assert sum(s.duration_ms for s in compiled.segments) == round(compiled.duration_s * 1000)
    check(data)  # the one-call path agrees


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
