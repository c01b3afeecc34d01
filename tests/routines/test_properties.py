"""Property tests: formatting round-trips, and no input crashes the language."""

from decimal import Decimal

from hypothesis import given, settings, strategies as st

from rehap_routines import RoutineError, check, decode, format_routine, parse
from rehap_routines.syntax import Blank, Comment, LinkMove, Number, Repeat, Routine, TimedMove, Wait

angles = st.decimals(min_value=-200, max_value=200, places=3, allow_nan=False, allow_infinity=False).map(Number)
durations = st.decimals(min_value=Decimal("0.001"), max_value=3600, places=3, allow_nan=False, allow_infinity=False).map(Number)
comments = st.none() | st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=20).map(str.strip)
comment_lines = st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=20).map(str.strip)

commands = st.one_of(
    st.builds(LinkMove, st.sampled_from(["femur", "tibia"]), angles, comments),
    st.builds(Wait, durations, comments),
    st.builds(TimedMove, durations, angles, st.none() | angles, comments),
    st.builds(TimedMove, durations, st.none(), angles, comments),
)


def _tidy(body):
    """Drops blank lines where the parser never makes them (start, end, runs)."""
    out = []
    for statement in body:
        if isinstance(statement, Blank) and (not out or isinstance(out[-1], Blank)):
            continue
        out.append(statement)
    while out and isinstance(out[-1], Blank):
        out.pop()
    return tuple(out)


statements = st.recursive(
    commands | st.builds(Comment, comment_lines) | st.just(Blank()),
    lambda inner: st.builds(
        Repeat,
        st.integers(1, 1000).map(lambda i: Number(Decimal(i))),
        st.lists(inner, min_size=1, max_size=4).map(_tidy).filter(
            lambda body: any(not isinstance(s, (Comment, Blank)) for s in body)
        ),
        comments,
        comments,
    ),
    max_leaves=12,
)
routines = st.lists(statements, max_size=12).map(lambda body: Routine(_tidy(body)))


@settings(max_examples=300, deadline=None)
@given(routines)
def test_formatted_routines_parse_back_unchanged(routine):
    text = format_routine(routine)
    assert parse(text) == routine
    assert format_routine(parse(text)) == text


@settings(max_examples=500, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("abdtTAB0123456789.-+ ;\n\r\tendrepaxé")), max_size=200))
def test_routine_like_text_never_raises_anything_else(text):
    try:
        check(text)
    except RoutineError as error:
        assert error.diagnostics and all(d.line >= 1 and d.column >= 1 for d in error.diagnostics)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_else(data):
    try:
        check(data)
    except RoutineError as error:
        assert error.diagnostics


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_random_unicode_never_raises_anything_else(text):
    try:
        check(text)
    except RoutineError:
        pass


def test_decode_and_parse_agree_on_a_bom():
    assert parse(decode(b"\xef\xbb\xbfa1")) == parse("a1")
