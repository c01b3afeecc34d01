"""Syntax tree -> canonical text.

Canonical means: lower-case commands in the paper's compact form
(`t5a30b45`), numbers without redundant zeros or signs, repeat bodies
indented by two spaces, comments as `; text`, single blank lines kept.
parse(format_routine(r)) == r for every routine r.
"""

from __future__ import annotations

from decimal import Decimal

from .syntax import Blank, Comment, LinkMove, Number, Repeat, Routine, Statement, TimedMove, Wait

INDENT = "  "


def format_number(value: Decimal) -> str:
    if value == 0:
        return "0"
    text = format(value.normalize(), "f")
    return text


def _with_comment(code: str, comment: str | None) -> str:
    if comment is None:
        return code
    return f"{code}  ;{' ' + comment if comment else ''}"


def _num(number: Number) -> str:
    return format_number(number.value)


def _lines(statement: Statement, depth: int) -> list[str]:
    pad = INDENT * depth
    if isinstance(statement, Blank):
        return [""]
    if isinstance(statement, Comment):
        return [pad + (f"; {statement.text}" if statement.text else ";")]
    if isinstance(statement, LinkMove):
        letter = "a" if statement.link == "femur" else "b"
        return [pad + _with_comment(letter + _num(statement.angle), statement.comment)]
    if isinstance(statement, Wait):
        return [pad + _with_comment("d" + _num(statement.duration), statement.comment)]
    if isinstance(statement, TimedMove):
        code = "t" + _num(statement.duration)
        if statement.femur is not None:
            code += "a" + _num(statement.femur)
        if statement.tibia is not None:
            code += "b" + _num(statement.tibia)
        return [pad + _with_comment(code, statement.comment)]
    if isinstance(statement, Repeat):
        out = [pad + _with_comment(f"repeat {_num(statement.count)}", statement.comment)]
        for inner in statement.body:
            out.extend(line.rstrip() for line in _lines(inner, depth + 1))
        out.append(pad + _with_comment("end", statement.end_comment))
        return out
    raise TypeError(f"not a statement: {statement!r}")


def format_routine(routine: Routine) -> str:
    lines: list[str] = []
    for statement in routine.body:
        lines.extend(_lines(statement, 0))
    return "\n".join(lines) + "\n" if lines else ""
