"""The Rehap routine language (routines/LANGUAGE.md): pure, no I/O.

    routine = parse(text, "knee.rehap")            # syntax errors -> RoutineError
    compiled = compile_routine(routine, limits)     # limit errors -> RoutineError
    compiled.duration_s, compiled.segments, compiled.pose_at(12.5)
    format_routine(routine)                          # canonical text
"""

from .compiler import MAX_SEGMENTS, CompiledRoutine, Pose, Segment, compile_routine
from .diagnostics import Diagnostic, RoutineError
from .formatter import format_routine
from .limits import DEFAULT_LIMITS, DEFAULT_SPEED_DEG_S, ENVELOPE, LINKS, Limits, LimitsError, LinkLimits, parse_limits
from .parser import decode, parse
from .syntax import Routine


def check(source: bytes | str, filename: str = "<routine>", limits: Limits = DEFAULT_LIMITS, start: Pose = Pose()) -> CompiledRoutine:
    """Decode, parse and compile in one go: the routine ready to run, or RoutineError."""
    text = decode(source, filename) if isinstance(source, bytes) else source
    return compile_routine(parse(text, filename), limits, start)


__all__ = [
    "CompiledRoutine", "DEFAULT_LIMITS", "DEFAULT_SPEED_DEG_S", "Diagnostic", "ENVELOPE", "LINKS", "Limits",
    "LimitsError", "LinkLimits", "MAX_SEGMENTS", "Pose", "Routine", "RoutineError", "Segment", "check",
    "compile_routine", "decode", "format_routine", "parse", "parse_limits",
]
