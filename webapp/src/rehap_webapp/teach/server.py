"""The teach-mode viser server: one per webapp process, on 127.0.0.1, behind
the webapp's authenticated proxy (``routers/teach.py``), never reached directly.

Nothing is drawn in viser's shared (broadcast) scene: each client that
connects gets its own scene and panel (``scene.ClientScene``, made with the
client's handles) for the teach view it came for. The proxy connects to
viser at ``/v/<view id>`` for a view's page (``/teach/v/<view id>/``); a
client at any other path (``/teach/`` itself) sees a panel saying to open
teach mode from the console. Views (``view.TeachView``) belong to the user
who opened them and are bounded in number (the least recently used go).

Threads: viser runs its own thread and event loop and calls our callbacks
from there or its thread pool; each view's state takes its own lock, the
registry ``self._lock``. A small animator thread plays replays and follows
the device; ``stop()`` ends it and viser's threads.
"""

from __future__ import annotations

import logging
import re
import threading
from typing import Any, Callable

from rehap_routines import Pose

from .scene import ClientScene
from .view import TeachPatient, TeachView

__all__ = ["MAX_VIEWS", "REFUSED_CLIENT_MESSAGES", "TeachPatient", "TeachServer", "TeachView", "upstream_path"]

log = logging.getLogger(__name__)

#: Client -> server messages viser would act on that we never allow: the share
#: tunnel (a public URL to this server through a third-party relay).
REFUSED_CLIENT_MESSAGES = frozenset({"ShareUrlRequest", "ShareUrlDisconnect"})

ANIMATION_HZ = 30.0
MAX_VIEWS = 64  # in all; a user's oldest views go first
MAX_VIEWS_PER_OWNER = 8
_VIEW_PATH = re.compile(r"^/v/([A-Za-z0-9_-]{8,64})/?(?:\?.*)?$")


def upstream_path(view_id: str | None) -> str:
    """The path the proxy connects to viser at for a view (``/`` for none)."""
    return f"/v/{view_id}" if view_id else "/"


class TeachServer:
    """Lazily started; ``start()`` and ``stop()`` may be called from any thread."""

    def __init__(self, device_state: Callable[[str], Pose | None] | None = None) -> None:
        self._device_state = device_state  # device id -> measured pose (read-only), or None
        self._lock = threading.RLock()
        self._start_lock = threading.Lock()
        self._server: Any = None
        self._stop = threading.Event()
        self._animator: threading.Thread | None = None
        self.refused_by_server = 0  # share-tunnel requests that reached viser and were refused there
        self.refused_by_proxy = 0  # the ones the proxy dropped before viser saw them
        self.views: dict[str, TeachView] = {}
        self._client_views: dict[int, TeachView] = {}  # viser client id -> the view it shows

    # ------------------------------------------------------------------ lifecycle

    def attach(self, loop: Any) -> None:
        """The webapp's loop (long polls wait on their own loop: nothing to keep)."""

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
            server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="small")
            server.scene.set_up_direction("+z")
            # the leg (x 0..0.9 m) in the left half of the view: viser's panel floats over the right half
            server.initial_camera.position = (0.9, -1.9, 0.75)
            server.initial_camera.look_at = (0.9, 0.0, 0.3)
            server.on_client_connect(self._client_connected)
            server.on_client_disconnect(self._client_disconnected)
            self._server = server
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
            with self._lock:
                self._client_views.clear()
                views = list(self.views.values())
            for view in views:
                with view.lock:
                    view.scenes.clear()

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

    # ------------------------------------------------------------------ views

    def open_view(self, owner: str, patient: TeachPatient, routine_text: str, *, start: Pose | None = None,
                  device_id: str | None = None, view_id: str | None = None) -> TeachView:
        """Loads a patient into the caller's view ``view_id`` (LookupError if it is not theirs), or a new one."""
        self.start()
        with self._lock:
            view = self.view(owner, view_id) if view_id else None
            if view is None:
                view = TeachView(owner)
                self.views[view.id] = view
                self._evict(owner)
            view.touch()
        view.load(patient, routine_text, start=start, device_id=device_id)
        return view

    def view(self, owner: str, view_id: str) -> TeachView:
        """The caller's view; LookupError (the same for someone else's) if there is none."""
        with self._lock:
            view = self.views.get(view_id)
            if view is None or view.owner != owner:
                raise LookupError(f"no teach view {view_id!r} of yours: open teach mode again (POST /api/teach/session)")
            view.touch()
            return view

    def _evict(self, owner: str) -> None:
        mine = sorted((v for v in self.views.values() if v.owner == owner), key=lambda v: v.last_used)
        gone = mine[:max(0, len(mine) - MAX_VIEWS_PER_OWNER)]
        rest = sorted((v for v in self.views.values() if v not in gone), key=lambda v: v.last_used)
        gone += rest[:max(0, len(rest) - MAX_VIEWS)]
        for view in gone:
            del self.views[view.id]
            view.close()

    def scenes(self, view_id: str) -> list[ClientScene]:
        """The viser clients drawing a view (for tests and diagnostics)."""
        view = self.views.get(view_id)
        if view is None:
            return []
        with view.lock:
            return [scene for scene in view.scenes.values() if isinstance(scene, ClientScene)]

    # ------------------------------------------------------------------ viser clients

    def _path_of(self, client_id: int) -> str:
        """The path a client connected to viser at (where the proxy put its view's id)."""
        connection = self._server._websock_server._live_connections.get(client_id) if self._server else None
        request = getattr(connection, "request", None)
        return str(getattr(request, "path", "/") or "/")

    def _client_connected(self, client: Any) -> None:
        match = _VIEW_PATH.match(self._path_of(client.client_id))
        with self._lock:
            view = self.views.get(match.group(1)) if match else None
            if view is None:
                view = TeachView("", view_id="none")  # a client of its own, with nothing to teach
            self._client_views[client.client_id] = view
        view.attach(client.client_id, ClientScene(view, client, follows_device=self._device_state is not None))

    def _client_disconnected(self, client: Any) -> None:
        with self._lock:
            view = self._client_views.pop(client.client_id, None)
        if view is not None:
            view.detach(client.client_id)

    # ------------------------------------------------------------------ animation

    def _animate(self) -> None:
        period = 1.0 / ANIMATION_HZ
        while not self._stop.wait(period):
            with self._lock:
                views = [v for v in self.views.values() if v.replaying or (v.device_id and v.scenes)]
            for view in views:
                try:
                    device = self._device_state(view.device_id) if self._device_state and view.device_id else None
                    view.animate(device)
                except Exception:  # the animator must outlive a bad frame
                    log.exception("teach mode: animation frame of view %s failed", view.id)
