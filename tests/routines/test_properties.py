"""Property tests: formatting round-trips, and no input crashes the language."""

from decimal import Decimal

from hypothesis import given, settings, strategies as st

from rehap_routines import ENVELOPE, Limits, LinkLimits, Pose, RoutineError, check, compile_routine, decode, format_routine, parse, trajectory
from rehap_routines.syntax import Blank, Comment, LinkMove, Number, Repeat, Routine, TimedMove, Wait

angles = st.decimals(min_value=-200, max_value=200, places=3, allow_nan=False, allow_infinity=False).map(Number)
durations = st.decimals(min_value=Decimal("0.001"), max_value=3600, places=3, allow_nan=False, allow_infinity=False).map(Number)
comments = st.none() | st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=20).map(str.strip) | st.integers(1001, 1300).map(lambda n: "x" * n)  # longer than a line of code may be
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


@st.composite
def patients(draw):
    def link(hard):
        low = draw(st.floats(hard.min_deg, hard.max_deg - 1))
        high = draw(st.floats(low + 0.5, hard.max_deg))
        return LinkLimits(min_deg=low, max_deg=high, max_speed_deg_s=draw(st.floats(0.1, 30)))

    limits = Limits(femur=link(ENVELOPE.femur), tibia=link(ENVELOPE.tibia))
    start = Pose(draw(st.floats(ENVELOPE.femur.min_deg, ENVELOPE.femur.max_deg)), draw(st.floats(ENVELOPE.tibia.min_deg, ENVELOPE.tibia.max_deg)))
    return limits, start


@settings(max_examples=300, deadline=None)
@given(routines, patients())
def test_whatever_compiles_stays_inside_the_patients_limits(routine, patient):
    """The safety property: a routine that checks never commands an angle
    outside the patient's range, nor a speed above the patient's limit."""
    limits, start = patient
    try:
        compiled = compile_routine(routine, limits, start)
    except RoutineError:
        return
    for segment in compiled.segments:
        for link, begin, end in (("femur", segment.femur_start_deg, segment.femur_end_deg), ("tibia", segment.tibia_start_deg, segment.tibia_end_deg)):
            mine = limits.link(link)
            assert mine.contains(end)
            assert trajectory.peak_speed(end - begin, segment.duration_ms / 1000) <= mine.max_speed_deg_s * (1 + 1e-9)
