"""``rehap/<id>/states``: the state publications batched, for followers that
store every record (the webapp's recorder) and need not wake 100 times a
second per device.

A batch is the ``state`` payloads published since the last one, exactly
as published (and recorded), one per line: newline-delimited JSON
(compact JSON has no raw newline, so splitting on ``\\n`` gives back each
payload byte for byte). A batch goes when it holds :data:`MAX_STATES` or
its oldest is :data:`PERIOD_S` old when the next state comes, and before
any other publication (an event, job progress, a connection change): a
follower then sees the seqs nearly in order. The server's timer sends
what a stream that stopped left (:meth:`StateBatcher.take_stale`).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

__all__ = ["MAX_STATES", "PERIOD_S", "StateBatcher", "split_states"]

MAX_STATES = 10
PERIOD_S = 0.1


class StateBatcher:
    """Thread-safe: states come from the link's reader thread, the rest
    from the event loop."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._pending: list[bytes] = []
        self._first_at = 0.0

    def add(self, payload: bytes) -> bytes | None:
        """Queues one state payload; returns a batch due now, or None."""
        now = self._clock()
        with self._lock:
            if not self._pending:
                self._first_at = now
            self._pending.append(payload)
            if len(self._pending) < MAX_STATES and now - self._first_at < PERIOD_S:
                return None
            return self._take_locked()

    def take(self) -> bytes | None:
        """Whatever is queued, as a batch (None if nothing)."""
        with self._lock:
            return self._take_locked() if self._pending else None

    def take_stale(self) -> bytes | None:
        """What is queued if its oldest is :data:`PERIOD_S` old (None otherwise)."""
        now = self._clock()
        with self._lock:
            return self._take_locked() if self._pending and now - self._first_at >= PERIOD_S else None

    def _take_locked(self) -> bytes:
        batch, self._pending = self._pending, []
        return b"\n".join(batch)


def split_states(batch: bytes) -> list[bytes]:
    """The payloads of a ``states`` batch, each as it was published."""
    return [line for line in batch.split(b"\n") if line]
