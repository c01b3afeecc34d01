"""The teach-mode viser server: one per webapp process, on 127.0.0.1, behind
the webapp's authenticated proxy (``routers/teach.py``), never reached directly.

One scene, shared by everyone on ``/teach/``: the selected patient's leg
(thigh and shank boxes with the patient's link lengths, hip and knee
spheres), the range of each joint drawn as a translucent sector with bars at
its ends, a rotation ring per joint that turns only about that joint's axis
(the knee's ring rides on the thigh), the last two taught positions as ghost
legs, optionally the real device's measured pose beside it, and a panel with
a slider per joint, "Add position" and the replay controls.

The leg you see is always the clamped one: a ring dragged past a limit turns
alone, the leg stops at the limit, and the ring snaps back to it on release.

Threads: viser runs its own thread and event loop and calls our callbacks
from its thread pool; everything here takes ``self._lock``. What the webapp's
event loop waits on (new lines) is handed over with ``call_soon_threadsafe``.
A small animator thread plays replays and follows the device; ``stop()``
ends it and viser's threads.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np

from rehap_routines import DEFAULT_LIMITS, CompiledRoutine, Limits, Pose, RoutineError, check

from .geometry import TaughtLine, angle_from_wxyz, clamp_pose, knee_and_ankle, teach_line, wxyz_for

__all__ = ["REFUSED_CLIENT_MESSAGES", "TeachPatient", "TeachServer"]

log = logging.getLogger(__name__)

#: Client -> server messages viser would act on that we never allow: the share
#: tunnel (a public URL to this server through a third-party relay).
REFUSED_CLIENT_MESSAGES = frozenset({"ShareUrlRequest", "ShareUrlDisconnect"})

SPEEDS = {"0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0, "10x": 10.0}
ANIMATION_HZ = 30.0
DEVICE_OFFSET_Y = 0.45  # the device's leg is drawn beside the virtual one
COLORS = {"leg": (226, 178, 150), "joint": (90, 90, 110), "limit": (70, 180, 110), "bar": (210, 60, 60),
          "ghost1": (90, 130, 220), "ghost2": (140, 170, 230), "device": (240, 150, 40), "bed": (200, 205, 215)}


@dataclass(frozen=True)
class TeachPatient:
    id: int
    name: str
    femur_m: float
    tibia_m: float
    limits: Limits


NO_PATIENT = TeachPatient(0, "", 0.42, 0.48, DEFAULT_LIMITS)


@dataclass
class _Line:
    seq: int
    session: int
    text: str
    duration_s: float
    femur_deg: float
    tibia_deg: float
    at_s: float


@dataclass
class _Replay:
    compiled: CompiledRoutine
    speed: float
    started: float
    trace: deque = field(default_factory=lambda: deque(maxlen=10_000))  # (routine time, Pose shown)
    done: bool = False


class TeachServer:
    """Lazily started; ``start()`` and ``stop()`` may be called from any thread."""

    def __init__(self, device_state: Callable[[str], Pose | None] | None = None) -> None:
        self._device_state = device_state  # device id -> measured pose (read-only), or None
        self._lock = threading.RLock()
        self._start_lock = threading.Lock()
        self._server: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self._stop = threading.Event()
        self._animator: threading.Thread | None = None
        self.refused_by_server = 0  # share-tunnel requests that reached viser and were refused there
        self.refused_by_proxy = 0  # the ones the proxy dropped before viser saw them
        # the session
        self.session = 0
        self.patient = NO_PATIENT
        self.owner: str | None = None
        self.device_id: str | None = None
        self.start_pose = Pose()
        self.routine_text = ""
        self.routine: CompiledRoutine | None = None
        self.routine_errors: list[dict[str, Any]] = []
        self.pose = Pose()  # the virtual leg, clamped
        self.from_pose = Pose()  # where the next taught line starts
        self.lines: list[_Line] = []
        self.taught: deque[Pose] = deque(maxlen=2)  # the carbon copies
        self.replay: _Replay | None = None
        self._h: dict[str, Any] = {}  # scene and GUI handles of the current build

    # ------------------------------------------------------------------ lifecycle

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    @property
    def started(self) -> bool:
        return self._server is not None

    @property
    def port(self) -> int:
        self.start()
        return int(self._server.get_port())

    def start(self) -> None:
        with self._start_lock:
            if self._server is not None:
                return
            import viser
            from viser import _messages

            # Never viser's all-interfaces default host, and port 0: the OS picks a free one (get_port() reads it back).
            server = viser.ViserServer(host="127.0.0.1", port=0, label="Rehap teach mode", verbose=False)
            # viser honours a client's share-tunnel request even with the button hidden:
            # take its handlers out, and make the method itself refuse.
            infra = server._websock_server
            for message in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
                if message in infra._incoming_handlers:
                    infra.unregister_handler(message)
                infra.register_handler(message, self._refuse_share)
            server.request_share_url = self._refuse_share_url  # type: ignore[method-assign]
            server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="medium")
            server.scene.set_up_direction("+z")
            server.initial_camera.position = (0.45, -1.35, 0.45)
            server.initial_camera.look_at = (0.4, 0.0, 0.15)
            self._server = server
            with self._lock:
                self._build()
            self._stop.clear()
            self._animator = threading.Thread(target=self._animate, name="teach-animator", daemon=True)
            self._animator.start()
            log.info("teach mode: viser on 127.0.0.1:%d", server.get_port())

    def stop(self) -> None:
        with self._start_lock:
            self._stop.set()
            if self._animator is not None:
                self._animator.join(5.0)
                self._animator = None
            if self._server is not None:
                self._server.stop()
                self._server = None

    def _refuse_share(self, client_id: Any, message: Any) -> None:
        self.refused_by_server += 1
        log.warning("teach mode: refused %s from viser client %s", type(message).__name__, client_id)

    def _refuse_share_url(self, *args: Any, **kwargs: Any) -> None:
        self.refused_by_server += 1
        log.warning("teach mode: refused a share URL: viser is reached only through the webapp")
        return None

    def count_refused(self, kind: str) -> None:
        """The proxy dropped a refused message before viser saw it."""
        with self._lock:
            self.refused_by_proxy += 1
        log.warning("teach mode: the proxy dropped a %s", kind)

    # ------------------------------------------------------------------ session

    def load(self, patient: TeachPatient, routine_text: str, *, start: Pose | None = None,
             device_id: str | None = None, owner: str | None = None) -> dict[str, Any]:
        self.start()
        with self._lock:
            self._stop_replay()
            self.session += 1
            self.patient, self.owner, self.device_id = patient, owner, device_id
            self.start_pose = start or Pose()
            self.taught.clear()
            self._set_routine(routine_text)
            self.pose = clamp_pose(self.from_pose.femur_deg, self.from_pose.tibia_deg, patient.limits)
            self._build()
            return self.state()

    def set_routine(self, routine_text: str) -> None:
        with self._lock:
            self._set_routine(routine_text)
            self._refresh_panel()

    def _set_routine(self, routine_text: str) -> None:
        self.routine_text = routine_text
        try:
            self.routine = check(routine_text, "editor", self.patient.limits, self.start_pose)
            self.routine_errors = []
            self.from_pose = self.routine.end
        except RoutineError as exc:
            self.routine = None
            self.routine_errors = [{"line": d.line, "col": d.column, "message": d.message} for d in exc.diagnostics]
            self.from_pose = self.start_pose

    def state(self) -> dict[str, Any]:
        with self._lock:
            replay = None
            if self.replay is not None:
                t = self._replay_time(self.replay)
                replay = {"speed": self.replay.speed, "t_s": round(min(t, self.replay.compiled.duration_s), 3),
                          "duration_s": self.replay.compiled.duration_s, "done": self.replay.done}
            return {
                "session": self.session, "patient_id": self.patient.id or None, "patient_name": self.patient.name,
                "owner": self.owner, "device_id": self.device_id,
                "link_lengths_m": {"femur": self.patient.femur_m, "tibia": self.patient.tibia_m},
                "limits": self.patient.limits.model_dump(),
                "pose": asdict(self.pose), "from_pose": asdict(self.from_pose),
                "routine_ok": self.routine is not None, "routine_errors": self.routine_errors,
                "routine_duration_s": self.routine.duration_s if self.routine else None,
                "last_seq": self.lines[-1].seq if self.lines else 0,
                "carbon_copies": [asdict(p) for p in self.taught], "replay": replay,
            }

    # ------------------------------------------------------------------ posing and teaching

    def set_pose(self, femur_deg: float, tibia_deg: float) -> Pose:
        """Moves the virtual leg (clamped to the patient's range); what dragging does."""
        with self._lock:
            self._show(clamp_pose(femur_deg, tibia_deg, self.patient.limits), move_rings=True)
            return self.pose

    def add_position(self) -> _Line:
        """Appends the leg's position as a ``t`` line; ValueError saying why not."""
        with self._lock:
            if not self.patient.id:
                raise ValueError("no patient is selected for teach mode (POST /api/teach/session)")
            if self.replay is not None and not self.replay.done:
                raise ValueError("a replay is playing: stop it before teaching a position")
            taught: TaughtLine = teach_line(self.from_pose, self.pose, self.patient.limits)
            seq = self.lines[-1].seq + 1 if self.lines else 1
            line = _Line(seq, self.session, taught.text, taught.duration_s, taught.pose.femur_deg,
                         taught.pose.tibia_deg, time.time())
            self.lines.append(line)
            del self.lines[:-1000]
            self.from_pose = taught.pose
            self.taught.appendleft(taught.pose)
            self._show_ghosts()
            self._refresh_panel()
        self._wake()
        return line

    def lines_after(self, after: int) -> list[dict[str, Any]]:
        with self._lock:
            return [asdict(line) for line in self.lines if line.seq > after]

    async def wait_lines(self, after: int, timeout_s: float) -> list[dict[str, Any]]:
        """The lines after ``after``, waiting up to ``timeout_s`` for one (on the webapp's loop)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            waiter = (loop, asyncio.Event())
            with self._lock:
                self._waiters.add(waiter)
            try:
                lines = self.lines_after(after)
                remaining = deadline - loop.time()
                if lines or remaining <= 0:
                    return lines
                try:
                    await asyncio.wait_for(waiter[1].wait(), remaining)
                except asyncio.TimeoutError:
                    pass
            finally:
                with self._lock:
                    self._waiters.discard(waiter)

    def _wake(self) -> None:
        """From viser's threads: set each waiter's event on its own event loop."""
        with self._lock:
            waiters = list(self._waiters)
        for loop, event in waiters:
            if not loop.is_closed():
                loop.call_soon_threadsafe(event.set)

    # ------------------------------------------------------------------ replay

    def start_replay(self, speed: float = 1.0, routine_text: str | None = None) -> dict[str, Any]:
        with self._lock:
            if routine_text is not None:
                self._set_routine(routine_text)
            if self.routine is None:
                raise ValueError("the routine does not check against this patient's limits: "
                                 + "; ".join(f"{e['line']}:{e['col']}: {e['message']}" for e in self.routine_errors[:3]))
            if not self.routine.segments:
                raise ValueError("the routine has no moves to replay")
            self.replay = _Replay(self.routine, float(speed), time.monotonic())
            self._set_rings_visible(False)
            self._refresh_panel()
            return self.state()

    def stop_replay(self) -> None:
        with self._lock:
            self._stop_replay()
            self._refresh_panel()

    def _stop_replay(self) -> None:
        if self.replay is not None:
            self.replay.done = True
        self._set_rings_visible(True)

    def replay_trace(self) -> list[tuple[float, Pose]]:
        with self._lock:
            return list(self.replay.trace) if self.replay else []

    def _replay_time(self, replay: _Replay) -> float:
        return (time.monotonic() - replay.started) * replay.speed

    def _animate(self) -> None:
        period = 1.0 / ANIMATION_HZ
        while not self._stop.wait(period):
            try:
                with self._lock:
                    replay = self.replay
                    if replay is not None and not replay.done:
                        t = min(self._replay_time(replay), replay.compiled.duration_s)
                        pose = replay.compiled.pose_at(t)  # rehap_routines' math, as the firmware's
                        replay.trace.append((t, pose))
                        self._show(pose, move_rings=False, clamp=False)
                        self._set_text("replay", f"Replay: {t:.1f} / {replay.compiled.duration_s:.1f} s")
                        if t >= replay.compiled.duration_s:
                            replay.done = True
                            self._set_rings_visible(True)
                            self._show(self.pose, move_rings=True)
                    self._follow_device()
            except Exception:  # the animator must outlive a bad frame
                log.exception("teach mode: animation frame failed")

    def _follow_device(self) -> None:
        frame = self._h.get("device")
        if frame is None or self._device_state is None or not self.device_id:
            return
        pose = self._device_state(self.device_id)
        frame["root"].visible = pose is not None
        if pose is not None:
            frame["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
            frame["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)

    # ------------------------------------------------------------------ the scene

    def _show(self, pose: Pose, *, move_rings: bool, clamp: bool = True) -> None:
        """Draws the virtual leg at ``pose`` (and makes it the taught pose unless replaying)."""
        if clamp:
            self.pose = pose
        h = self._h
        if not h:
            return
        h["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
        h["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)
        if move_rings:
            h["hip_ring"].wxyz = wxyz_for("femur", pose.femur_deg)
            h["knee_ring"].wxyz = wxyz_for("tibia", pose.tibia_deg)
        if clamp:
            for link, slider in (("femur", h["femur_slider"]), ("tibia", h["tibia_slider"])):
                if abs(slider.value - pose.of(link)) > 1e-9:
                    slider.value = pose.of(link)
            self._refresh_panel()

    def _set_rings_visible(self, visible: bool) -> None:
        for name in ("hip_ring", "knee_ring"):
            if name in self._h:
                self._h[name].visible = visible

    def _set_text(self, name: str, content: str) -> None:
        handle = self._h.get(name)
        if handle is not None and handle.content != content:
            handle.content = content

    def _refresh_panel(self) -> None:
        if not self._h:
            return
        p = self.pose
        try:
            next_line = teach_line(self.from_pose, p, self.patient.limits).text
        except ValueError:
            next_line = "(no move: the leg is where the last line ends)"
        self._set_text("pose", f"**Hip (a)** {p.femur_deg:g}°  **Knee (b)** {p.tibia_deg:g}°  \nNext line: `{next_line}`")
        recent = [line.text for line in self.lines if line.session == self.session][-5:]
        self._set_text("lines", "Taught: " + (" · ".join(f"`{t}`" for t in recent) if recent else "nothing yet"))
        if self.replay is None or self.replay.done:
            ok = "ready" if self.routine is not None else f"{len(self.routine_errors)} error(s) in the routine"
            self._set_text("replay", f"Replay: {ok}")

    def _on_ring(self, link: str, event: Any) -> None:
        with self._lock:
            if self.replay is not None and not self.replay.done:
                return
            angle = angle_from_wxyz(link, tuple(event.target.wxyz))
            femur = angle if link == "femur" else self.pose.femur_deg
            tibia = angle if link == "tibia" else self.pose.tibia_deg
            # the leg follows the clamped angle while dragging; the ring snaps to it on release
            pose = clamp_pose(femur, tibia, self.patient.limits, previous=self.pose)
            self._show(pose, move_rings=event.phase == "end")

    def _on_slider(self, link: str, value: float) -> None:
        with self._lock:
            if abs(self.pose.of(link) - value) <= 1e-9 or (self.replay is not None and not self.replay.done):
                return
            femur = value if link == "femur" else self.pose.femur_deg
            tibia = value if link == "tibia" else self.pose.tibia_deg
            self._show(clamp_pose(femur, tibia, self.patient.limits), move_rings=True)

    def _on_add(self, client: Any) -> None:
        try:
            self.add_position()
        except ValueError as exc:
            if client is not None:
                client.add_notification("Not added", str(exc), auto_close_seconds=5.0, color="red")

    def _on_replay(self, client: Any) -> None:
        try:
            self.start_replay(SPEEDS.get(self._h["speed"].value, 1.0))
        except ValueError as exc:
            if client is not None:
                client.add_notification("No replay", str(exc), auto_close_seconds=6.0, color="red")

    def _build(self) -> None:
        """(Re)draws the scene and the panel for the current patient."""
        server = self._server
        if server is None:
            return
        self._h = {}
        server.scene.reset()
        server.gui.reset()
        scene, gui, patient = server.scene, server.gui, self.patient
        lf, lt, limits = patient.femur_m, patient.tibia_m, patient.limits
        h: dict[str, Any] = {}

        scene.add_box("/bed", color=COLORS["bed"], dimensions=(1.3, 0.6, 0.04), position=(0.45, 0.0, -0.08),
                      cast_shadow=False)
        self._add_sector("/limits/femur", lf * 0.95, limits.femur.min_deg, limits.femur.max_deg, elevation_sign=1.0)
        h["femur"] = scene.add_frame("/leg/femur", show_axes=False, wxyz=wxyz_for("femur", self.pose.femur_deg))
        self._add_segment("/leg/femur/thigh", lf, 0.09, COLORS["leg"])
        scene.add_icosphere("/leg/hip", radius=0.055, color=COLORS["joint"])
        self._add_sector("/leg/femur/knee_limits", lt * 0.95, limits.tibia.min_deg, limits.tibia.max_deg,
                         elevation_sign=-1.0, position=(lf, 0.0, 0.0))
        h["knee"] = scene.add_frame("/leg/femur/knee", show_axes=False, position=(lf, 0.0, 0.0),
                                    wxyz=wxyz_for("tibia", self.pose.tibia_deg))
        self._add_segment("/leg/femur/knee/shank", lt, 0.075, COLORS["leg"])
        scene.add_icosphere("/leg/femur/knee/joint", radius=0.048, color=COLORS["joint"])
        scene.add_box("/leg/femur/knee/foot", color=COLORS["leg"], dimensions=(0.05, 0.09, 0.16),
                      position=(lt, 0.0, 0.07))
        ring = dict(active_axes=(True, False, True), disable_axes=True, disable_sliders=True, depth_test=False,
                    line_width=4.0)
        h["hip_ring"] = scene.add_transform_controls("/leg/hip_ring", scale=0.32,
                                                     wxyz=wxyz_for("femur", self.pose.femur_deg), **ring)
        h["knee_ring"] = scene.add_transform_controls("/leg/femur/knee_ring", scale=0.26, position=(lf, 0.0, 0.0),
                                                      wxyz=wxyz_for("tibia", self.pose.tibia_deg), **ring)
        # async callbacks: viser awaits them on its loop in the order the messages came (its thread
        # pool would run a drag's updates out of order); they only take our lock, briefly
        async def hip_moved(event: Any) -> None:
            self._on_ring("femur", event)

        async def knee_moved(event: Any) -> None:
            self._on_ring("tibia", event)

        h["hip_ring"].on_update(hip_moved)
        h["knee_ring"].on_update(knee_moved)

        h["ghosts"] = [self._add_leg(f"/ghost{i}", COLORS[f"ghost{i + 1}"], opacity, visible=False)
                       for i, opacity in enumerate((0.5, 0.3))]
        if self.device_id and self._device_state is not None:
            h["device"] = self._add_leg("/device", COLORS["device"], 0.75, visible=False, offset_y=DEVICE_OFFSET_Y)
            scene.add_label("/device/label", f"device {self.device_id}", position=(0.0, 0.0, 0.25))

        title = f"**{patient.name}**" if patient.id else "**No patient selected** — open teach mode from the console."
        gui.add_markdown(
            f"{title}  \nThigh {lf:.3f} m, shank {lt:.3f} m  \n"
            f"Hip a {limits.femur.min_deg:g}…{limits.femur.max_deg:g}° at ≤ {limits.femur.max_speed_deg_s:g}°/s  \n"
            f"Knee b {limits.tibia.min_deg:g}…{limits.tibia.max_deg:g}° at ≤ {limits.tibia.max_speed_deg_s:g}°/s")
        h["femur_slider"] = gui.add_slider("Hip a (°)", limits.femur.min_deg, limits.femur.max_deg, 0.1,
                                           self.pose.femur_deg)
        h["tibia_slider"] = gui.add_slider("Knee b (°)", limits.tibia.min_deg, limits.tibia.max_deg, 0.1,
                                           self.pose.tibia_deg)
        async def femur_slid(event: Any) -> None:
            self._on_slider("femur", float(event.target.value))

        async def tibia_slid(event: Any) -> None:
            self._on_slider("tibia", float(event.target.value))

        h["femur_slider"].on_update(femur_slid)
        h["tibia_slider"].on_update(tibia_slid)
        h["pose"] = gui.add_markdown("")
        h["add"] = gui.add_button("Add position", hint="Append the leg's position to the editor as a t line (Enter)",
                                  color="green", disabled=not patient.id)
        h["add"].on_click(lambda event: self._on_add(event.client))
        h["lines"] = gui.add_markdown("")
        with gui.add_folder("Replay"):
            h["speed"] = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value="1x")
            h["replay_button"] = gui.add_button("Replay routine")
            h["stop_button"] = gui.add_button("Stop replay")
            h["replay"] = gui.add_markdown("")
        h["replay_button"].on_click(lambda event: self._on_replay(event.client))
        h["stop_button"].on_click(lambda event: self.stop_replay())
        self._h = h
        self._show_ghosts()
        self._refresh_panel()

    def _add_segment(self, name: str, length: float, thickness: float, color: tuple[int, int, int],
                     opacity: float | None = None) -> Any:
        return self._server.scene.add_box(name, color=color, dimensions=(length, thickness, thickness),
                                          position=(length / 2.0, 0.0, 0.0), opacity=opacity)

    def _add_leg(self, root: str, color: tuple[int, int, int], opacity: float, *, visible: bool,
                 offset_y: float = 0.0) -> dict[str, Any]:
        scene, lf, lt = self._server.scene, self.patient.femur_m, self.patient.tibia_m
        leg = {"root": scene.add_frame(root, show_axes=False, position=(0.0, offset_y, 0.0), visible=visible)}
        leg["femur"] = scene.add_frame(f"{root}/femur", show_axes=False)
        self._add_segment(f"{root}/femur/thigh", lf, 0.085, color, opacity)
        leg["knee"] = scene.add_frame(f"{root}/femur/knee", show_axes=False, position=(lf, 0.0, 0.0))
        self._add_segment(f"{root}/femur/knee/shank", lt, 0.07, color, opacity)
        return leg

    def _show_ghosts(self) -> None:
        for leg, pose in zip(self._h.get("ghosts", []), list(self.taught) + [None, None]):
            leg["root"].visible = pose is not None
            if pose is not None:
                leg["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
                leg["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)

    def _add_sector(self, name: str, radius: float, lo_deg: float, hi_deg: float, *, elevation_sign: float,
                    position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """A joint's allowed range: a translucent fan in the x-z plane and a bar at each end."""
        scene = self._server.scene
        steps = max(2, int(abs(hi_deg - lo_deg) / 3.0))
        angles = np.radians(np.linspace(lo_deg, hi_deg, steps + 1)) * elevation_sign
        rim = np.stack([np.cos(angles), np.zeros_like(angles), np.sin(angles)], axis=1) * radius
        vertices = np.vstack([np.zeros((1, 3)), rim]).astype(np.float32)
        faces = np.array([[0, i, i + 1] for i in range(1, steps + 1)], dtype=np.uint32)
        scene.add_mesh_simple(name, vertices, faces, color=COLORS["limit"], opacity=0.22, side="double",
                              position=position, cast_shadow=False, receive_shadow=False)
        for end, angle in (("min", lo_deg), ("max", hi_deg)):
            link = "femur" if elevation_sign > 0 else "tibia"
            scene.add_frame(f"{name}_{end}", show_axes=False, position=position, wxyz=wxyz_for(link, angle))
            scene.add_box(f"{name}_{end}/bar", color=COLORS["bar"], dimensions=(radius, 0.012, 0.012),
                          position=(radius / 2.0, 0.0, 0.0), opacity=0.8)

    def knee_and_ankle(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        with self._lock:
            return knee_and_ankle(self.pose, self.patient.femur_m, self.patient.tibia_m)
