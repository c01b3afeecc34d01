"""One teach view: what a console tab is teaching, free of viser.

A view is opened by ``POST /api/teach/session`` for one patient and belongs
to the user who opened it; two therapists, or two tabs for two patients,
have two views, each with its own leg (the patient's link lengths and
limits), pose, taught lines and replay. Every viser client showing the view
(the console's frame, or a tab opened from it) is one of its ``scenes``; a
change is drawn on each of them.

Threads: viser's callbacks, the animator and the webapp's worker threads all
take ``lock``. The webapp's long polls wait on their own event loop and are
woken with ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from rehap_routines import DEFAULT_LIMITS, CompiledRoutine, Limits, Pose, RoutineError, check

from .geometry import clamp_pose, teach_line

__all__ = ["NO_PATIENT", "Scene", "TaughtPosition", "TeachPatient", "TeachView"]

MAX_LINES = 1000  # the lines a view keeps for the console's polls


@dataclass(frozen=True)
class TeachPatient:
    id: int
    name: str
    femur_m: float
    tibia_m: float
    limits: Limits


NO_PATIENT = TeachPatient(0, "", 0.42, 0.48, DEFAULT_LIMITS)


@dataclass
class TaughtPosition:
    seq: int
    session: int
    text: str
    duration_s: float
    femur_deg: float
    tibia_deg: float
    at_s: float


@dataclass
class Replay:
    compiled: CompiledRoutine
    speed: float
    started: float
    trace: deque = field(default_factory=lambda: deque(maxlen=10_000))  # (routine time, Pose shown)
    done: bool = False

    def time_s(self) -> float:
        return (time.monotonic() - self.started) * self.speed

    @property
    def playing(self) -> bool:
        return not self.done


class Scene(Protocol):
    """What a view asks of each viser client drawing it (``scene.ClientScene``)."""

    def rebuild(self) -> None: ...
    def show_pose(self, pose: Pose, *, move_rings: bool, taught: bool = True) -> None: ...
    def show_ghosts(self) -> None: ...
    def refresh_panel(self) -> None: ...
    def set_rings_visible(self, visible: bool) -> None: ...
    def show_replay(self, t_s: float, duration_s: float) -> None: ...
    def show_device(self, pose: Pose | None) -> None: ...


class TeachView:
    def __init__(self, owner: str, *, view_id: str | None = None) -> None:
        self.id = view_id or secrets.token_urlsafe(16)
        self.owner = owner  # the user (or token) who opened it: nobody else reaches it
        self.lock = threading.RLock()
        self.last_used = time.monotonic()
        self.session = 0  # how many times a patient was loaded into it
        self.patient = NO_PATIENT
        self.device_id: str | None = None
        self.start_pose = Pose()
        self.routine_text = ""
        self.routine: CompiledRoutine | None = None
        self.routine_errors: list[dict[str, Any]] = []
        self.pose = Pose()  # the virtual leg, clamped
        self.from_pose = Pose()  # where the next taught line starts
        self.lines: list[TaughtPosition] = []
        self.taught: deque[Pose] = deque(maxlen=2)  # the carbon copies
        self.replay: Replay | None = None
        self.scenes: dict[int, Scene] = {}  # viser client id -> its drawing of this view
        self.closed = False
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()

    @property
    def url(self) -> str:
        return f"/teach/v/{self.id}/"

    def touch(self) -> None:
        self.last_used = time.monotonic()

    # ------------------------------------------------------------------ loading

    def load(self, patient: TeachPatient, routine_text: str, *, start: Pose | None, device_id: str | None) -> None:
        with self.lock:
            self._stop_replay()
            self.session += 1
            self.patient, self.device_id = patient, device_id
            self.start_pose = start or Pose()
            self.taught.clear()
            self._set_routine(routine_text)
            self.pose = clamp_pose(self.from_pose.femur_deg, self.from_pose.tibia_deg, patient.limits)
            for scene in list(self.scenes.values()):
                scene.rebuild()

    def set_routine(self, routine_text: str, taught_through: int | None = None) -> None:
        with self.lock:
            self._set_routine(routine_text, taught_through)
            self._each("refresh_panel")

    def _set_routine(self, routine_text: str, taught_through: int | None = None) -> None:
        """``taught_through``: the newest taught line the editor's text has (its seq). A text sent
        before a newer line reached the editor (the console's debounced post, late) must not move
        where the next line starts back to where that text ends: it starts after the newest line."""
        self.routine_text = routine_text
        try:
            self.routine = check(routine_text, "editor", self.patient.limits, self.start_pose)
            self.routine_errors = []
            self.from_pose = self.routine.end
            if taught_through is not None and self.lines and self.lines[-1].seq > taught_through:
                self.from_pose = Pose(femur_deg=self.lines[-1].femur_deg, tibia_deg=self.lines[-1].tibia_deg)
        except RoutineError as exc:
            self.routine = None
            self.routine_errors = [{"line": d.line, "col": d.column, "message": d.message} for d in exc.diagnostics]
            self.from_pose = self.start_pose

    def state(self) -> dict[str, Any]:
        with self.lock:
            replay = None
            if self.replay is not None:
                replay = {"speed": self.replay.speed,
                          "t_s": round(min(self.replay.time_s(), self.replay.compiled.duration_s), 3),
                          "duration_s": self.replay.compiled.duration_s, "done": self.replay.done}
            return {
                "view": self.id, "url": self.url, "session": self.session,
                "patient_id": self.patient.id or None, "patient_name": self.patient.name,
                "owner": self.owner, "device_id": self.device_id,
                "link_lengths_m": {"femur": self.patient.femur_m, "tibia": self.patient.tibia_m},
                "limits": self.patient.limits.model_dump(),
                "pose": asdict(self.pose), "from_pose": asdict(self.from_pose),
                "routine_ok": self.routine is not None, "routine_errors": self.routine_errors,
                "routine_duration_s": self.routine.duration_s if self.routine else None,
                "last_seq": self.lines[-1].seq if self.lines else 0,
                "carbon_copies": [asdict(p) for p in self.taught], "replay": replay,
                "clients": len(self.scenes),
            }

    # ------------------------------------------------------------------ posing and teaching

    @property
    def replaying(self) -> bool:
        return self.replay is not None and self.replay.playing

    def set_pose(self, femur_deg: float, tibia_deg: float, previous: Pose | None = None, *,
                 move_rings: bool = True) -> Pose:
        """Moves the virtual leg, clamped to the patient's range (``previous``: a drag's continuity)."""
        with self.lock:
            if not self.replaying:
                self.pose = clamp_pose(femur_deg, tibia_deg, self.patient.limits, previous=previous)
                for scene in list(self.scenes.values()):
                    scene.show_pose(self.pose, move_rings=move_rings)
            return self.pose

    def add_position(self) -> TaughtPosition:
        """Appends the leg's position as a ``t`` line; ValueError saying why not."""
        with self.lock:
            if self.closed:
                raise ValueError("this teach view was closed: open teach mode again from the console")
            if not self.patient.id:
                raise ValueError("no patient is selected for teach mode (POST /api/teach/session)")
            if self.replaying:
                raise ValueError("a replay is playing: stop it before teaching a position")
            taught = teach_line(self.from_pose, self.pose, self.patient.limits)
            seq = self.lines[-1].seq + 1 if self.lines else 1
            line = TaughtPosition(seq, self.session, taught.text, taught.duration_s, taught.pose.femur_deg,
                                  taught.pose.tibia_deg, time.time())
            self.lines.append(line)
            del self.lines[:-MAX_LINES]
            self.from_pose = taught.pose
            self.taught.appendleft(taught.pose)
            self._each("show_ghosts")
            self._each("refresh_panel")
        self.wake()
        return line

    def lines_after(self, after: int) -> list[dict[str, Any]]:
        with self.lock:
            return [asdict(line) for line in self.lines if line.seq > after]

    async def wait_lines(self, after: int, timeout_s: float) -> list[dict[str, Any]]:
        """The lines after ``after``, waiting up to ``timeout_s`` for one (on the caller's loop)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            waiter = (loop, asyncio.Event())
            with self.lock:
                self._waiters.add(waiter)
            try:
                lines = self.lines_after(after)
                remaining = deadline - loop.time()
                if lines or remaining <= 0 or self.closed:
                    return lines
                try:
                    await asyncio.wait_for(waiter[1].wait(), remaining)
                except asyncio.TimeoutError:
                    pass
            finally:
                with self.lock:
                    self._waiters.discard(waiter)

    def wake(self) -> None:
        """From any thread: set each waiter's event on its own event loop."""
        with self.lock:
            waiters = list(self._waiters)
        for loop, event in waiters:
            if not loop.is_closed():
                loop.call_soon_threadsafe(event.set)

    # ------------------------------------------------------------------ replay

    def start_replay(self, speed: float = 1.0, routine_text: str | None = None, taught_through: int | None = None) -> None:
        with self.lock:
            if routine_text is not None:
                self._set_routine(routine_text, taught_through)
            if self.routine is None:
                raise ValueError("the routine does not check against this patient's limits: "
                                 + "; ".join(f"{e['line']}:{e['col']}: {e['message']}" for e in self.routine_errors[:3]))
            if not self.routine.segments:
                raise ValueError("the routine has no moves to replay")
            self.replay = Replay(self.routine, float(speed), time.monotonic())
            self._each("set_rings_visible", False)
            self._each("refresh_panel")

    def stop_replay(self) -> None:
        with self.lock:
            self._stop_replay()
            self._each("refresh_panel")

    def _stop_replay(self) -> None:
        if self.replay is not None and self.replay.playing:
            self.replay.done = True
            for scene in list(self.scenes.values()):
                scene.show_pose(self.pose, move_rings=True)
        self._each("set_rings_visible", True)

    def replay_trace(self) -> list[tuple[float, Pose]]:
        with self.lock:
            return list(self.replay.trace) if self.replay else []

    def animate(self, device_pose: Pose | None) -> None:
        """One animation frame: the replay's pose (rehap_routines' math, as the firmware's) and the device's."""
        with self.lock:
            replay = self.replay
            if replay is not None and replay.playing:
                t = min(replay.time_s(), replay.compiled.duration_s)
                pose = replay.compiled.pose_at(t)
                replay.trace.append((t, pose))
                for scene in list(self.scenes.values()):
                    scene.show_pose(pose, move_rings=False, taught=False)
                    scene.show_replay(t, replay.compiled.duration_s)
                if t >= replay.compiled.duration_s:
                    self._stop_replay()
                    self._each("refresh_panel")
            if self.device_id:
                self._each("show_device", device_pose)

    # ------------------------------------------------------------------ scenes

    def attach(self, client_id: int, scene: Scene) -> None:
        with self.lock:
            self.scenes[client_id] = scene
            scene.rebuild()

    def detach(self, client_id: int) -> None:
        with self.lock:
            self.scenes.pop(client_id, None)

    def close(self) -> None:
        """Evicted or its owner gone: its scenes show that it ended, its polls return."""
        with self.lock:
            self.closed = True
            self._stop_replay()
            self.patient = NO_PATIENT
            for scene in list(self.scenes.values()):
                scene.rebuild()
        self.wake()

    def _each(self, method: str, *args: Any) -> None:
        for scene in list(self.scenes.values()):
            getattr(scene, method)(*args)
