"""One viser client's drawing of a teach view (``view.TeachView``), made with
the client's own handles (``client.scene``, ``client.gui``): nothing here is
seen by another client.

The scene: the patient's leg (thigh and shank boxes with the patient's link
lengths, hip and knee spheres), the range of each joint drawn as a
translucent sector with bars at its ends, a rotation ring per joint that
turns only about that joint's axis (the knee's ring rides on the thigh), the
last two taught positions as ghost legs, optionally the real device's
measured pose beside it, and a panel with a slider per joint, "Add
position" and the replay controls.

The leg you see is always the clamped one: a ring dragged past a limit turns
alone, the leg stops at the limit, and the ring snaps back to it on release.
Every method runs with the view's lock held (the view calls them, or a
callback here takes it first).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rehap_routines import Pose

from .geometry import angle_from_wxyz, teach_line, wxyz_for
from .view import TeachView

__all__ = ["ClientScene", "SPEEDS"]

SPEEDS = {"0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0, "10x": 10.0}
DEVICE_OFFSET_Y = 0.45  # the device's leg is drawn beside the virtual one
COLORS = {"leg": (226, 178, 150), "joint": (90, 90, 110), "limit": (70, 180, 110), "bar": (210, 60, 60),
          "ghost1": (90, 130, 220), "ghost2": (140, 170, 230), "device": (240, 150, 40), "bed": (200, 205, 215)}
NOT_OPEN = "**No patient selected** — open teach mode from the console's editor (Teach tab)."
ENDED = "**This teach view has ended** — open teach mode again from the console."


class ClientScene:
    def __init__(self, view: TeachView, client: Any, *, follows_device: bool) -> None:
        self.view = view
        self.client = client
        self.follows_device = follows_device
        self.h: dict[str, Any] = {}  # the handles of the current build

    # ------------------------------------------------------------------ what the view asks

    def rebuild(self) -> None:
        """(Re)draws the scene and the panel for the view's patient."""
        view, scene, gui = self.view, self.client.scene, self.client.gui
        self.h = {}
        scene.reset()
        gui.reset()
        patient, pose = view.patient, view.pose
        lf, lt, limits = patient.femur_m, patient.tibia_m, patient.limits
        h: dict[str, Any] = {}

        scene.add_box("/bed", color=COLORS["bed"], dimensions=(1.3, 0.6, 0.04), position=(0.45, 0.0, -0.08),
                      cast_shadow=False)
        self._add_sector("/limits/femur", lf * 0.95, limits.femur.min_deg, limits.femur.max_deg, elevation_sign=1.0)
        h["femur"] = scene.add_frame("/leg/femur", show_axes=False, wxyz=wxyz_for("femur", pose.femur_deg))
        self._add_segment("/leg/femur/thigh", lf, 0.09, COLORS["leg"])
        scene.add_icosphere("/leg/hip", radius=0.055, color=COLORS["joint"])
        self._add_sector("/leg/femur/knee_limits", lt * 0.95, limits.tibia.min_deg, limits.tibia.max_deg,
                         elevation_sign=-1.0, position=(lf, 0.0, 0.0))
        h["knee"] = scene.add_frame("/leg/femur/knee", show_axes=False, position=(lf, 0.0, 0.0),
                                    wxyz=wxyz_for("tibia", pose.tibia_deg))
        self._add_segment("/leg/femur/knee/shank", lt, 0.075, COLORS["leg"])
        scene.add_icosphere("/leg/femur/knee/joint", radius=0.048, color=COLORS["joint"])
        scene.add_box("/leg/femur/knee/foot", color=COLORS["leg"], dimensions=(0.05, 0.09, 0.16),
                      position=(lt, 0.0, 0.07))
        ring = dict(active_axes=(True, False, True), disable_axes=True, disable_sliders=True, depth_test=False,
                    line_width=4.0, visible=bool(patient.id) and not view.replaying)
        h["hip_ring"] = scene.add_transform_controls("/leg/hip_ring", scale=0.32,
                                                     wxyz=wxyz_for("femur", pose.femur_deg), **ring)
        h["knee_ring"] = scene.add_transform_controls("/leg/femur/knee_ring", scale=0.26, position=(lf, 0.0, 0.0),
                                                      wxyz=wxyz_for("tibia", pose.tibia_deg), **ring)

        # async callbacks: viser awaits them on its loop in the order the messages came (its thread
        # pool would run a drag's updates out of order); they only take the view's lock, briefly
        async def hip_moved(event: Any) -> None:
            self._on_ring("femur", event)

        async def knee_moved(event: Any) -> None:
            self._on_ring("tibia", event)

        h["hip_ring"].on_update(hip_moved)
        h["knee_ring"].on_update(knee_moved)

        h["ghosts"] = [self._add_leg(f"/ghost{i}", COLORS[f"ghost{i + 1}"], opacity, visible=False)
                       for i, opacity in enumerate((0.5, 0.3))]
        if view.device_id and self.follows_device:
            h["device"] = self._add_leg("/device", COLORS["device"], 0.75, visible=False, offset_y=DEVICE_OFFSET_Y)
            scene.add_label("/device/label", f"device {view.device_id}", position=(0.0, 0.0, 0.25))

        if not patient.id:
            gui.add_markdown(ENDED if view.closed else NOT_OPEN)
            self.h = h
            return
        gui.add_markdown(
            f"**{patient.name}**  \nThigh {lf:.3f} m, shank {lt:.3f} m  \n"
            f"Hip a {limits.femur.min_deg:g}…{limits.femur.max_deg:g}° at ≤ {limits.femur.max_speed_deg_s:g}°/s  \n"
            f"Knee b {limits.tibia.min_deg:g}…{limits.tibia.max_deg:g}° at ≤ {limits.tibia.max_speed_deg_s:g}°/s")
        h["femur_slider"] = gui.add_slider("Hip a (°)", limits.femur.min_deg, limits.femur.max_deg, 0.1,
                                           pose.femur_deg)
        h["tibia_slider"] = gui.add_slider("Knee b (°)", limits.tibia.min_deg, limits.tibia.max_deg, 0.1,
                                           pose.tibia_deg)

        async def femur_slid(event: Any) -> None:
            self._on_slider("femur", float(event.target.value))

        async def tibia_slid(event: Any) -> None:
            self._on_slider("tibia", float(event.target.value))

        h["femur_slider"].on_update(femur_slid)
        h["tibia_slider"].on_update(tibia_slid)
        h["pose"] = gui.add_markdown("")
        h["add"] = gui.add_button("Add position", hint="Append the leg's position to the editor as a t line (Enter)",
                                  color="green")
        h["add"].on_click(lambda _event: self._on_add())
        h["lines"] = gui.add_markdown("")
        with gui.add_folder("Replay"):
            h["speed"] = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value="1x")
            h["replay_button"] = gui.add_button("Replay routine")
            h["stop_button"] = gui.add_button("Stop replay")
            h["replay"] = gui.add_markdown("")
        h["replay_button"].on_click(lambda _event: self._on_replay())
        h["stop_button"].on_click(lambda _event: self.view.stop_replay())
        self.h = h
        self.show_ghosts()
        self.refresh_panel()

    def show_pose(self, pose: Pose, *, move_rings: bool, taught: bool = True) -> None:
        """Draws the leg at ``pose``: the taught pose (sliders and panel follow) or a replay's."""
        h = self.h
        if "femur" not in h:
            return
        h["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
        h["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)
        if move_rings:
            h["hip_ring"].wxyz = wxyz_for("femur", pose.femur_deg)
            h["knee_ring"].wxyz = wxyz_for("tibia", pose.tibia_deg)
        if taught and "femur_slider" in h:
            for link, slider in (("femur", h["femur_slider"]), ("tibia", h["tibia_slider"])):
                if abs(slider.value - pose.of(link)) > 1e-9:
                    slider.value = pose.of(link)
            self.refresh_panel()

    def show_ghosts(self) -> None:
        for leg, pose in zip(self.h.get("ghosts", []), list(self.view.taught) + [None, None]):
            leg["root"].visible = pose is not None
            if pose is not None:
                leg["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
                leg["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)

    def refresh_panel(self) -> None:
        if "pose" not in self.h:
            return
        view, p = self.view, self.view.pose
        try:
            next_line = teach_line(view.from_pose, p, view.patient.limits).text
        except ValueError:
            next_line = "(no move: the leg is where the last line ends)"
        self._set_text("pose", f"**Hip (a)** {p.femur_deg:g}°  **Knee (b)** {p.tibia_deg:g}°  \nNext line: `{next_line}`")
        recent = [line.text for line in view.lines if line.session == view.session][-5:]
        self._set_text("lines", "Taught: " + (" · ".join(f"`{t}`" for t in recent) if recent else "nothing yet"))
        if not view.replaying:
            ok = "ready" if view.routine is not None else f"{len(view.routine_errors)} error(s) in the routine"
            self._set_text("replay", f"Replay: {ok}")

    def set_rings_visible(self, visible: bool) -> None:
        for name in ("hip_ring", "knee_ring"):
            if name in self.h:
                self.h[name].visible = visible and bool(self.view.patient.id)

    def show_replay(self, t_s: float, duration_s: float) -> None:
        self._set_text("replay", f"Replay: {t_s:.1f} / {duration_s:.1f} s")

    def show_device(self, pose: Pose | None) -> None:
        frame = self.h.get("device")
        if frame is None:
            return
        frame["root"].visible = pose is not None
        if pose is not None:
            frame["femur"].wxyz = wxyz_for("femur", pose.femur_deg)
            frame["knee"].wxyz = wxyz_for("tibia", pose.tibia_deg)

    # ------------------------------------------------------------------ this client's input

    def _on_ring(self, link: str, event: Any) -> None:
        view = self.view
        with view.lock:
            if view.replaying or not view.patient.id:
                return
            angle = angle_from_wxyz(link, tuple(event.target.wxyz))
            femur = angle if link == "femur" else view.pose.femur_deg
            tibia = angle if link == "tibia" else view.pose.tibia_deg
            # the leg follows the clamped angle while dragging; the ring snaps to it on release
            view.set_pose(femur, tibia, previous=view.pose, move_rings=event.phase == "end")

    def _on_slider(self, link: str, value: float) -> None:
        view = self.view
        with view.lock:
            if abs(view.pose.of(link) - value) <= 1e-9:
                return
            femur = value if link == "femur" else view.pose.femur_deg
            tibia = value if link == "tibia" else view.pose.tibia_deg
            view.set_pose(femur, tibia)

    def _on_add(self) -> None:
        try:
            self.view.add_position()
        except ValueError as exc:
            self.client.add_notification("Not added", str(exc), auto_close_seconds=5.0, color="red")

    def _on_replay(self) -> None:
        try:
            with self.view.lock:
                speed = SPEEDS.get(self.h["speed"].value, 1.0) if "speed" in self.h else 1.0
            self.view.start_replay(speed)
        except ValueError as exc:
            self.client.add_notification("No replay", str(exc), auto_close_seconds=6.0, color="red")

    # ------------------------------------------------------------------ drawing helpers

    def _set_text(self, name: str, content: str) -> None:
        handle = self.h.get(name)
        if handle is not None and handle.content != content:
            handle.content = content

    def _add_segment(self, name: str, length: float, thickness: float, color: tuple[int, int, int],
                     opacity: float | None = None) -> Any:
        return self.client.scene.add_box(name, color=color, dimensions=(length, thickness, thickness),
                                         position=(length / 2.0, 0.0, 0.0), opacity=opacity)

    def _add_leg(self, root: str, color: tuple[int, int, int], opacity: float, *, visible: bool,
                 offset_y: float = 0.0) -> dict[str, Any]:
        scene, lf, lt = self.client.scene, self.view.patient.femur_m, self.view.patient.tibia_m
        leg = {"root": scene.add_frame(root, show_axes=False, position=(0.0, offset_y, 0.0), visible=visible)}
        leg["femur"] = scene.add_frame(f"{root}/femur", show_axes=False)
        self._add_segment(f"{root}/femur/thigh", lf, 0.085, color, opacity)
        leg["knee"] = scene.add_frame(f"{root}/femur/knee", show_axes=False, position=(lf, 0.0, 0.0))
        self._add_segment(f"{root}/femur/knee/shank", lt, 0.07, color, opacity)
        return leg

    def _add_sector(self, name: str, radius: float, lo_deg: float, hi_deg: float, *, elevation_sign: float,
                    position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """A joint's allowed range: a translucent fan in the x-z plane and a bar at each end."""
        scene = self.client.scene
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
