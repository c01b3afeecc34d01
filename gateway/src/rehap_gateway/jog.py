"""Capture-mode jog: the therapist moves the real leg with a slider per link.

Each :meth:`Jogger.jog` sets where the links should go (a target per link;
``None`` keeps that link) and counts as a keep-alive. The jogger streams
short segments (:data:`STEP_MS` each) from where the last one ended towards
the targets, each step no longer than the patient's speed limit allows
(peak speed = 2.6018 × step / T along the trajectory, so a step is at most
``v_max × T / 2.6018``), and keeps at most :data:`QUEUE_AHEAD` segments on
the device so that letting go of a slider stops the leg within a few
hundred milliseconds. Every segment is checked against the patient's
limits here (:func:`jobs.checks.check_segments`) and again by the device.

**Dead-man.** Without a jog or a keep-alive for :data:`DEADMAN_MS` (500 ms)
the jogger sends ``hold`` (a stop command: it overtakes a lost frame), then
``cancel`` to flush what is queued, and lets go of the device: it is IDLE,
holding the leg where it stopped, and nothing moves until a person jogs
again. A fault or a lost link ends the jog the same way.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Callable

from rehap_routines import DEFAULT_LIMITS, Limits, Pose, Segment
from rehap_routines.trajectory import PEAK_SPEED_FACTOR

from .jobs import CommandRefused, DeviceControl, JobRunner, PatientSettings, check_segments
from .jobs.checks import POSITION_UNKNOWN_HINT
from .link import monotonic_ms
from .protocol import Cancel, DeviceState, Hold, QueueSegment, StateReport

__all__ = ["DEADMAN_MS", "Jogger"]

log = logging.getLogger(__name__)

DEADMAN_MS = 500
STEP_MS = 200
QUEUE_AHEAD = 2  # segments sent but not completed, at most
TICK_S = 0.02
#: Of the patient's speed limit, at the peak of each short step: capture mode
#: is for placing the leg, not exercising it, and short steps overshoot more.
JOG_SPEED_FRACTION = 0.5


class Jogger:
    """One capture-mode session at a time, on the device behind ``control``."""

    def __init__(self, control: DeviceControl, runner: JobRunner,
                 on_change: Callable[[str, str], None] | None = None, *, clock: Callable[[], int] = monotonic_ms) -> None:
        self.control = control
        self.runner = runner
        self._on_change = on_change or (lambda state, reason: None)
        self._clock = clock
        self.state = "off"  # off | starting | jogging
        self.reason = ""
        self.limits: Limits = DEFAULT_LIMITS
        self.target: dict[str, float] = {}
        self.pose: dict[str, float] = {}  # end of the last segment sent
        self.last_keepalive_ms = 0
        self._sent_ids: list[int] = []
        self._task: asyncio.Task | None = None
        self._lock = asyncio.Lock()
        self.deadman_trips = 0
        control.on_link(self._on_link)

    @property
    def active(self) -> bool:
        return self.state != "off"

    async def jog(self, femur_deg: float | None, tibia_deg: float | None, limits: Limits | None = None,
                  patient: PatientSettings = PatientSettings()) -> None:
        """Moves towards the targets; starts the jog if it is off."""
        for name, value in (("femur", femur_deg), ("tibia", tibia_deg)):
            if value is None:
                continue
            if not math.isfinite(value):
                raise CommandRefused("out_of_limits", f"{name} target is not a number")
            mine = (limits or self.limits).link(name)
            if not mine.contains(value):
                raise CommandRefused("out_of_limits", f"{name} target {value:g} deg is outside the limits {mine.range_text()}")
        async with self._lock:
            if self.state == "off":
                await self._begin(limits or DEFAULT_LIMITS, patient)
            elif limits is not None and limits != self.limits:
                raise CommandRefused("wrong_state", "the limits cannot change during a jog: let it stop first")
            if femur_deg is not None:
                self.target["femur"] = femur_deg
            if tibia_deg is not None:
                self.target["tibia"] = tibia_deg
            self.last_keepalive_ms = self._clock()

    def keepalive(self) -> None:
        if self.state == "off":
            raise CommandRefused("wrong_state", "no jog is active")
        self.last_keepalive_ms = self._clock()

    async def _begin(self, limits: Limits, patient: PatientSettings) -> None:
        control = self.control
        if self.runner.active:
            raise CommandRefused("job_active", f"job {self.runner.job.job_id} is {self.runner.job.state.value}")
        if control.owner is not None:
            raise CommandRefused("job_active", f"the device is in use by the {control.owner}")
        report = await control.current_report()
        state = DeviceState(report.state)
        if state == DeviceState.FAULT:
            raise CommandRefused("wrong_state", "the device has a latched fault: clear it first")
        if state not in (DeviceState.LOCKED, DeviceState.IDLE):
            raise CommandRefused("wrong_state", f"the device is {state.name}")
        if not report.position_valid:
            raise CommandRefused("position_unknown", f"cannot jog: {POSITION_UNKNOWN_HINT}")
        control.owner = "jog"
        self._set("starting", "")
        try:
            _, report = await control.configure_and_unlock(limits, patient)
        except CommandRefused:
            control.owner = None
            self._set("off", "could not start")
            raise
        self.limits = limits
        self.pose = {"femur": report.femur_reference_deg, "tibia": report.tibia_reference_deg}
        self.target = dict(self.pose)
        self._sent_ids = []
        self.last_keepalive_ms = self._clock()
        self._set("jogging", "")
        self._task = asyncio.get_running_loop().create_task(self._run(), name="rehap-jog")

    async def _run(self) -> None:
        try:
            while self.state == "jogging":
                await asyncio.sleep(TICK_S)
                if self.state != "jogging":
                    return
                if self._clock() - self.last_keepalive_ms > DEADMAN_MS:
                    self.deadman_trips += 1
                    self._stop(f"dead-man: no keep-alive for {DEADMAN_MS} ms")
                    return
                report = self.control.report
                if report is None:
                    continue
                if report.state == DeviceState.FAULT:
                    self._stop("device fault")
                    return
                self._feed(report)
        except Exception:  # noqa: BLE001 - a bug must still stop the leg
            log.exception("jog loop")
            self._stop("internal error")

    def _feed(self, report: StateReport) -> None:
        done = report.last_completed_segment_id
        self._sent_ids = [i for i in self._sent_ids if i > done]
        if len(self._sent_ids) >= QUEUE_AHEAD or report.queue_credits <= 1:
            return
        step_s = STEP_MS / 1000
        end = {}
        for name in ("femur", "tibia"):
            max_step = JOG_SPEED_FRACTION * self.limits.link(name).max_speed_deg_s * step_s / PEAK_SPEED_FACTOR
            delta = self.target[name] - self.pose[name]
            end[name] = self.pose[name] + max(-max_step, min(max_step, delta))
        if all(abs(end[n] - self.pose[n]) < 1e-4 for n in end):
            return  # there: the device holds the last end
        segment = Segment(0, 0, STEP_MS, self.pose["femur"], end["femur"], self.pose["tibia"], end["tibia"], 0)
        problems = check_segments((segment,), self.limits, Pose(self.pose["femur"], self.pose["tibia"]))
        if problems:
            self._stop("; ".join(problems))
            return
        segment_id = self.control.allocate_segment_ids(1)
        try:
            self.control.submit(QueueSegment(segment_id=segment_id, duration_ms=STEP_MS,
                                             femur_start_deg=segment.femur_start_deg, femur_end_deg=segment.femur_end_deg,
                                             tibia_start_deg=segment.tibia_start_deg, tibia_end_deg=segment.tibia_end_deg))
        except CommandRefused:
            self._stop("link lost")
            return
        self._sent_ids.append(segment_id)
        self.pose = end

    def _stop(self, reason: str) -> None:
        """Hold, flush, let go. Only ever takes motion away."""
        if self.state == "off":
            return
        for message in (Hold(), Cancel()):
            try:
                self.control.submit(message)
            except CommandRefused:
                break
        if self.control.owner == "jog":
            self.control.owner = None
        log.info("jog stopped: %s", reason)
        self._set("off", reason)

    def _on_link(self, kind: str, detail: object) -> None:
        if kind == "disconnected" and self.state != "off":
            if self.control.owner == "jog":
                self.control.owner = None
            self._set("off", f"link lost: {detail}")

    def _set(self, state: str, reason: str) -> None:
        self.state, self.reason = state, reason
        try:
            self._on_change(state, reason)
        except Exception:  # noqa: BLE001
            log.exception("jog listener failed")

    def snapshot(self) -> dict:
        return {"state": self.state, "reason": self.reason, "target": dict(self.target), "pose": dict(self.pose),
                "deadman_trips": self.deadman_trips}
