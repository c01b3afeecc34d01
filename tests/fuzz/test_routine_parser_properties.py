"""Property tests of the routine language under bad input, beyond
tests/routines/test_properties.py (which has the round trip of generated
trees, random bytes / text and the limits' safety property):

- valid routine text with random edits (characters inserted, deleted,
  replaced) either checks or raises RoutineError, and every diagnostic's
  line and column lie inside the text, in ``FILE:LINE:COL: message`` form;
- one bad character put into one line of a valid routine is reported on
  that line, at or before its column, and nothing else is, but for the
  knock-on of a broken ``repeat`` or ``end`` line (the parser skips a line it
  cannot read, so the block's other end is reported unmatched);
- valid routines written as a person might (any letter case, spaces between
  word and number, tabs, comments, CRLF) compile, last exactly their moves'
  and waits' total, and end at their last targets;
- a target outside the envelope at a known line is reported at that line.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal

from hypothesis import HealthCheck, given, settings, strategies as st

from rehap_routines import DEFAULT_LIMITS, ENVELOPE, RoutineError, check, parse, trajectory
from rehap_routines.parser import _LINE_BREAK

LOOSE = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# a t move at least this long is within the default speed limit whatever its start and end
SAFE_T_S = math.ceil(max(trajectory.shortest_duration(ENVELOPE.link(link).max_deg - ENVELOPE.link(link).min_deg,
                                                      DEFAULT_LIMITS.link(link).max_speed_deg_s)
                         for link in ("femur", "tibia")))


def _angle(link: str):
    hard = ENVELOPE.link(link)
    return st.integers(int(hard.min_deg * 2), int(hard.max_deg * 2)).map(lambda half: Decimal(half) / 2)


@st.composite
def written_routines(draw):
    """(text, expected duration in ms, expected final pose): t moves and waits, maybe in a repeat, written loosely."""
    word = lambda w: draw(st.sampled_from([w.lower(), w.upper(), w.capitalize()]))  # noqa: E731
    gap = lambda: draw(st.sampled_from(["", " ", "\t", "  "]))  # noqa: E731
    comment = lambda: draw(st.sampled_from(["", "  ; hold the knee", " ;", "\t; ok é ñ"]))  # noqa: E731
    lines, total_ms, pose = [], 0, None

    def body(depth: int) -> int:
        nonlocal pose
        ms = 0
        for _ in range(draw(st.integers(1, 4))):
            if draw(st.booleans()):
                seconds = SAFE_T_S + draw(st.integers(0, 20))
                femur, tibia = draw(_angle("femur")), draw(_angle("tibia"))
                lines.append("  " * depth + f"{word('t')}{gap()}{seconds}{gap()}{word('a')}{gap()}{femur}"
                             f"{gap()}{word('b')}{gap()}{tibia}{comment()}")
                pose, ms = (float(femur), float(tibia)), ms + seconds * 1000
            else:
                millis = draw(st.integers(1, 20_000))
                lines.append("  " * depth + f"{word('d')}{gap()}{Decimal(millis) / 1000}{comment()}")
                ms += millis
        return ms

    for _ in range(draw(st.integers(1, 4))):
        if draw(st.booleans()):
            count = draw(st.integers(1, 3))
            lines.append(f"{word('repeat')} {count}{comment()}")
            total_ms += count * body(1)
            lines.append(f"{word('end')}{comment()}")
        else:
            total_ms += body(0)
        if draw(st.booleans()):
            lines.append(draw(st.sampled_from(["", "; a comment line", "   "])))
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return newline.join(lines) + newline, total_ms, pose


def _assert_inside(error: RoutineError, text: str) -> None:
    lines = _LINE_BREAK.split(text.removeprefix("\ufeff"))
    assert error.diagnostics
    for d, shown in zip(error.diagnostics, str(error).splitlines()):
        assert 1 <= d.line <= len(lines) and 1 <= d.column <= len(lines[d.line - 1]) + 1, (d, lines[d.line - 1:d.line])
        assert re.fullmatch(rf"<routine>:{d.line}:{d.column}: .+", shown), shown


@LOOSE
@given(written_routines())
def test_loosely_written_valid_routines_compile_to_their_exact_duration(routine) -> None:
    text, total_ms, pose = routine
    compiled = check(text)
    assert compiled.duration_ms == total_ms
    if pose is not None:
        end = compiled.pose_at(compiled.duration_s)
        assert math.isclose(end.femur_deg, pose[0], abs_tol=1e-9) and math.isclose(end.tibia_deg, pose[1], abs_tol=1e-9)


edits = st.lists(st.tuples(st.sampled_from(["insert", "delete", "replace"]), st.integers(0, 10_000),
                           st.characters(blacklist_categories=("Cs",))), min_size=1, max_size=6)


@LOOSE
@given(written_routines(), edits)
def test_edited_routines_check_or_point_inside_the_text(routine, changes) -> None:
    text = routine[0]
    for kind, where, char in changes:
        at = where % (len(text) + 1)
        if kind == "insert":
            text = text[:at] + char + text[at:]
        elif kind == "delete":
            text = text[:at] + text[at + 1:]
        else:
            text = text[:at] + char + text[at + 1:]
    try:
        check(text)
    except RoutineError as error:
        _assert_inside(error, text)


@LOOSE
@given(written_routines(), st.integers(0, 10_000), st.integers(0, 10_000),
       st.sampled_from(list("#,°@!?$%&*/\\|<>{}[]()=~`^\"'") + ["\u00a0", "\u0663", "\x00", "\u202e"]))
def test_one_bad_character_is_reported_on_its_line_and_nowhere_else(routine, which, where, bad) -> None:
    lines = _LINE_BREAK.split(routine[0])
    code_lines = [i for i, line in enumerate(lines) if line.partition(";")[0].strip()]
    index = code_lines[which % len(code_lines)]
    code = lines[index].partition(";")[0]
    at = where % (len(code.rstrip()) + 1)
    lines[index] = lines[index][:at] + bad + lines[index][at:]
    text = "\n".join(lines)
    try:
        parse(text)
    except RoutineError as error:
        mine = [d for d in error.diagnostics if d.line == index + 1]
        assert mine and mine[0].column <= at + 1, (error.report(), lines[index])
        knock_on = ("'end' without a matching 'repeat'", "this repeat block is never closed")
        assert all(d.message.startswith(knock_on) for d in error.diagnostics if d.line != index + 1), error.report()
    else:
        raise AssertionError(f"{lines[index]!r} parsed")


@LOOSE
@given(written_routines(), st.integers(0, 10_000), st.sampled_from(["femur", "tibia"]), st.integers(1, 500))
def test_a_target_outside_the_envelope_is_reported_at_its_line(routine, which, link, beyond) -> None:
    lines = _LINE_BREAK.split(routine[0])
    hard = ENVELOPE.link(link)
    index = which % (len(lines) + 1)
    target = hard.max_deg + beyond if beyond % 2 else hard.min_deg - beyond
    lines.insert(index, f"t{SAFE_T_S * 10} {'a' if link == 'femur' else 'b'}{target}")
    try:
        check("\n".join(lines))
    except RoutineError as error:
        assert index + 1 in {d.line for d in error.diagnostics}, error.report()
    else:
        raise AssertionError("a target outside the envelope checked")
