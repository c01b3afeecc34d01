"""Syntax tree + limits + start pose -> motion segments, checked.

A segment moves both links from their start to their end angles along the
trajectory of trajectory.py, in a whole number of milliseconds. A wait is a
segment whose angles do not change. Segments are what the gateway streams to
the device, whose own checks repeat these (defence in depth).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from decimal import Decimal
from typing import Iterator

from . import trajectory
from .diagnostics import DiagnosticSink
from .limits import DEFAULT_LIMITS, ENVELOPE, LINKS, Limits
from .syntax import LinkMove, Number, Repeat, Routine, Statement, TimedMove, Wait

MAX_SEGMENTS = 100_000
MAX_ROUTINE_MS = 24 * 3600 * 1000  # CPM sessions run up to 24 h (REFERENCE.md)


@dataclass(frozen=True)
class Pose:
    femur_deg: float = 0.0
    tibia_deg: float = 0.0

    def of(self, link: str) -> float:
        return self.femur_deg if link == "femur" else self.tibia_deg


@dataclass(frozen=True)
class Segment:
    index: int
    start_ms: int
    duration_ms: int
    femur_start_deg: float
    femur_end_deg: float
    tibia_start_deg: float
    tibia_end_deg: float
    line: int  # where it came from in the routine's text

    @property
    def end_ms(self) -> int:
        return self.start_ms + self.duration_ms

    @property
    def is_wait(self) -> bool:
        return self.femur_start_deg == self.femur_end_deg and self.tibia_start_deg == self.tibia_end_deg

    def pose_at(self, t_ms: float) -> Pose:
        """Pose at absolute routine time t_ms, which should lie in this segment."""
        local_s = (t_ms - self.start_ms) / 1000.0
        duration_s = self.duration_ms / 1000.0
        return Pose(
            trajectory.position(self.femur_start_deg, self.femur_end_deg, duration_s, local_s),
            trajectory.position(self.tibia_start_deg, self.tibia_end_deg, duration_s, local_s),
        )

    def peak_speed_deg_s(self, link: str) -> float:
        start, end = (
            (self.femur_start_deg, self.femur_end_deg) if link == "femur" else (self.tibia_start_deg, self.tibia_end_deg)
        )
        return trajectory.peak_speed(end - start, self.duration_ms / 1000.0)


@dataclass(frozen=True)
class CompiledRoutine:
    start: Pose
    segments: tuple[Segment, ...]
    limits: Limits

    @property
    def duration_ms(self) -> int:
        return self.segments[-1].end_ms if self.segments else 0

    @property
    def duration_s(self) -> float:
        return self.duration_ms / 1000.0

    @property
    def end(self) -> Pose:
        if not self.segments:
            return self.start
        last = self.segments[-1]
        return Pose(last.femur_end_deg, last.tibia_end_deg)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", [s.start_ms for s in self.segments])

    def pose_at(self, t_s: float) -> Pose:
        """Angles of both links at t_s seconds after the routine starts."""
        t_ms = t_s * 1000.0
        if not self.segments or not t_ms > 0:
            return self.start
        if t_ms >= self.duration_ms:
            return self.end
        return self.segments[bisect.bisect_right(self._starts, t_ms) - 1].pose_at(t_ms)

    def peak_speed_deg_s(self) -> dict[str, float]:
        return {
            link: max((s.peak_speed_deg_s(link) for s in self.segments), default=0.0) for link in LINKS
        }


def _ceil_ms(seconds: float) -> int:
    return max(1, math.ceil(seconds * 1000.0 - 1e-9))


def _segment_count(body: tuple[Statement, ...]) -> int:
    total = 0
    for statement in body:
        if isinstance(statement, Repeat):
            total += int(statement.count.value) * _segment_count(statement.body)
        elif isinstance(statement, (LinkMove, TimedMove, Wait)):
            total += 1
        if total > MAX_SEGMENTS:
            return total  # no need to count further: it is too big already
    return total


class _Compiler:
    def __init__(self, routine: Routine, limits: Limits, start: Pose, sink: DiagnosticSink):
        self.limits = limits
        self.link_limits = {link: limits.link(link) for link in LINKS}
        self.sink = sink
        self.pose = {"femur": start.femur_deg, "tibia": start.tibia_deg}
        self.time_ms = 0
        self.segments: list[Segment] = []
        self.routine = routine

    def _steps(self, body: tuple[Statement, ...]) -> Iterator[Statement]:
        for statement in body:
            if isinstance(statement, Repeat):
                for _ in range(int(statement.count.value)):
                    yield from self._steps(statement.body)
            elif isinstance(statement, (LinkMove, TimedMove, Wait)):
                yield statement

    def _target(self, link: str, number: Number | None, line: int) -> float | None:
        if number is None:
            return self.pose[link]
        angle = float(number.value)
        hard, mine = ENVELOPE.link(link), self.limits.link(link)
        if not hard.contains(angle):
            self.sink.error(line, number.column, f"{link} angle {number.value} deg is outside the device envelope {hard.range_text()}")
            return None
        if not mine.contains(angle):
            self.sink.error(line, number.column, f"{link} angle {number.value} deg is outside the limits {mine.range_text()}")
            return None
        return angle

    def run(self) -> None:
        for step in self._steps(self.routine.body):
            if isinstance(step, Wait):
                self._emit(step.line, int(step.duration.value * 1000), dict(self.pose), step.column)
            elif isinstance(step, LinkMove):
                self._link_move(step)
            else:
                self._timed_move(step)
            if self.time_ms > MAX_ROUTINE_MS:
                self.sink.error(step.line, step.column, f"the routine runs longer than {MAX_ROUTINE_MS // 3_600_000} h by here")
                return

    def _link_move(self, step: LinkMove) -> None:
        target = self._target(step.link, step.angle, step.line)
        if target is None or target == self.pose[step.link]:
            return  # already there: nothing to move, no time spent
        speed = self.limits.link(step.link).max_speed_deg_s
        duration_ms = _ceil_ms(trajectory.shortest_duration(target - self.pose[step.link], speed))
        self._emit(step.line, duration_ms, {**self.pose, step.link: target}, step.column)

    def _timed_move(self, step: TimedMove) -> None:
        targets = {
            "femur": self._target("femur", step.femur, step.line),
            "tibia": self._target("tibia", step.tibia, step.line),
        }
        if None in targets.values():
            return
        duration_s = float(step.duration.value)
        too_fast, shortest_s = [], 0.0
        for link in LINKS:
            delta = targets[link] - self.pose[link]
            speed, limit = trajectory.peak_speed(delta, duration_s), self.limits.link(link).max_speed_deg_s
            if speed > limit * (1 + 1e-9):
                too_fast.append(f"the {link} moves {abs(delta):g} deg, peaking at {speed:.2f} deg/s (limit {limit:g} deg/s)")
                shortest_s = max(shortest_s, trajectory.shortest_duration(delta, limit))
        if too_fast:
            # One message for both links, with the time that satisfies both.
            shortest = math.ceil(shortest_s * 1000 - 1e-9) / 1000
            self.sink.error(
                step.line, step.duration.column,
                f"too fast: in {step.duration.value} s {' and '.join(too_fast)}; the shortest allowed time is {shortest:g} s",
            )
            self.pose = targets  # go on from the target, so later lines are checked from where they start
            return
        self._emit(step.line, int(step.duration.value * 1000), targets, step.column)

    def _emit(self, line: int, duration_ms: int, end: dict[str, float], column: int) -> None:
        for link in LINKS:
            # A link this step leaves where it was may still be outside the
            # patient's range (the leg started there): holding it there is not allowed.
            mine = self.link_limits[link]
            if end[link] == self.pose[link] and not mine.contains(end[link]):
                self.sink.error(
                    line, column,
                    f"the {link} is at {end[link]:g} deg here, outside the limits {mine.range_text()}: "
                    f"move it into range first",
                )
                return
        self.segments.append(
            Segment(
                len(self.segments), self.time_ms, duration_ms,
                self.pose["femur"], end["femur"], self.pose["tibia"], end["tibia"], line,
            )
        )
        self.time_ms += duration_ms
        self.pose = end


def compile_routine(routine: Routine, limits: Limits = DEFAULT_LIMITS, start: Pose = Pose()) -> CompiledRoutine:
    """Checks the routine against the limits from `start`; raises RoutineError
    listing every problem, or returns the segments. Nothing partial is returned."""
    sink = DiagnosticSink(routine.filename)
    for link in LINKS:
        angle = start.of(link)
        if not (math.isfinite(angle) and ENVELOPE.link(link).contains(angle)):
            sink.error(1, 1, f"start position: {link} at {angle:g} deg is outside the device envelope {ENVELOPE.link(link).range_text()}")
    sink.raise_if_any()
    count = _segment_count(routine.body)
    if count > MAX_SEGMENTS:
        repeats = [s for s in routine.body if isinstance(s, Repeat)]
        biggest = max(repeats, key=lambda r: _segment_count((r,)), default=None)
        line, column = (biggest.line, biggest.column) if biggest else (1, 1)
        sink.error(line, column, f"the routine expands to more than {MAX_SEGMENTS} moves; use fewer repetitions")
        sink.raise_if_any()
    compiler = _Compiler(routine, limits, start, sink)
    compiler.run()
    sink.raise_if_any()
    return CompiledRoutine(start, tuple(compiler.segments), limits)
