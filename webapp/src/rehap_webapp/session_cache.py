"""The principals of recently read session cookies, kept for a second or two.

Every request of a signed-in browser used to look its session up in the
database: under the 20-device benchmark a quarter of a REST request's
time (one more query, and one more wait for the GIL after it;
docs/SCALE.md). A cookie's principal read from the database is kept
here for ``ttl_s`` and used instead.

What it may not change:

- A session ended by this webapp (logout, a new login on the same
  cookie) opens nothing from that moment: it is forgotten before its row
  is deleted and again after the commit, and for ``ttl_s`` after a forget
  its key is not kept (a tombstone), so a request in between reads the
  database; a read that was under way as it ended is not kept either
  (the generation below).
- The expiry is checked on every use, as in the database.
- A change made elsewhere (another webapp instance's logout, a user
  disabled in the database) holds here at most ``ttl_s`` later.
- A WebSocket's periodic re-check reads the database, not this.

Only session cookies: an API token is rare, and its revocation must hold
at once wherever it is used.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .auth import Principal

__all__ = ["SessionCache"]


@dataclass(frozen=True)
class _Entry:
    principal: "Principal"  # its expires_s: the session's own end (wall clock, as stored)
    read_at: float  # monotonic: when the database said so


class SessionCache:
    """Keyed by the cookie's hash (the database's key): never the secret itself."""

    def __init__(self, ttl_s: float, max_entries: int = 10_000) -> None:
        """``ttl_s`` 0: nothing is kept."""
        self.ttl_s = ttl_s
        self.max_entries = max_entries
        self._entries: dict[str, _Entry] = {}
        self._forgotten: dict[str, float] = {}  # key -> monotonic time of its last forget (tombstones)
        self._generation = 0  # moves on at every forget: a read begun before one is not kept
        self._lock = threading.Lock()

    def get(self, key: str) -> "Principal | None":
        """The cached principal of this session, if read less than ``ttl_s`` ago and not expired."""
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                return None
            if time.monotonic() - entry.read_at >= self.ttl_s or entry.principal.expires_s < time.time():
                del self._entries[key]
                return None
            return entry.principal

    def generation(self) -> int:
        """Taken before the database is read; :meth:`put` keeps the answer only if nothing ended since."""
        with self._lock:
            return self._generation

    def put(self, key: str, principal: "Principal", generation: int, read_at: float) -> None:
        """``principal`` as the database gave it (with its session's ``expires_s``); ``read_at``:
        ``time.monotonic()`` taken before the read, so an entry is never younger than its data."""
        with self._lock:
            if (generation != self._generation or self.ttl_s <= 0 or principal.expires_s is None
                    or self._tombstoned(key)):
                return
            if len(self._entries) >= self.max_entries:
                self._drop_stale()
                if len(self._entries) >= self.max_entries:
                    return  # full of fresh entries: read the database until some age out
            self._entries[key] = _Entry(principal, read_at)

    def forget(self, key: str) -> None:
        """The session is ending here: its cookie is read from the database (where it is, or soon
        is, gone) until ``ttl_s`` after the last forget. Call it before the delete and after the commit."""
        now = time.monotonic()
        with self._lock:
            self._generation += 1
            self._entries.pop(key, None)
            for old in [k for k, at in self._forgotten.items() if now - at >= self.ttl_s]:
                del self._forgotten[old]
            self._forgotten[key] = now

    def _tombstoned(self, key: str) -> bool:
        at = self._forgotten.get(key)
        return at is not None and time.monotonic() - at < self.ttl_s

    def _drop_stale(self) -> None:
        now = time.monotonic()
        for key in [k for k, e in self._entries.items() if now - e.read_at >= self.ttl_s]:
            del self._entries[key]
