"""Teach mode (DESIGN §8, paper §4.2): a viser 3D leg the therapist poses to
write ``t`` lines, and replays of the editor's routine on it.

- ``geometry``: angles, limits and the ``t`` line, without viser;
- ``server``: the viser server (127.0.0.1 only, share tunnel refused);
- ``proxy``: the webapp's authenticated way in (``/teach/``), HTTP and WebSocket.
"""

from .server import REFUSED_CLIENT_MESSAGES, TeachPatient, TeachServer

__all__ = ["REFUSED_CLIENT_MESSAGES", "TeachPatient", "TeachServer"]
