"""Teach mode (DESIGN §8, paper §4.2): a viser 3D leg the therapist poses to
write ``t`` lines, and replays of the editor's routine on it.

- ``geometry``: angles, limits and the ``t`` line, without viser;
- ``view``: one console tab's teach view (patient, pose, lines, replay), without viser;
- ``scene``: one viser client's drawing of a view, with that client's own handles;
- ``server``: the viser server (127.0.0.1 only, share tunnel refused) and the views;
- ``proxy``: the webapp's authenticated way in (``/teach/``), HTTP and WebSocket.
"""

from .server import REFUSED_CLIENT_MESSAGES, TeachServer, upstream_path
from .view import TeachPatient, TeachView

__all__ = ["REFUSED_CLIENT_MESSAGES", "TeachPatient", "TeachServer", "TeachView", "upstream_path"]
