"""What start-up made is kept out of the garbage collector's way.

A long-running process (the gateway, the webapp) calls
:func:`freeze_startup_heap` once it serves: every object alive then
(modules, classes, functions, the app's routes and caches: ~150 000 in
the webapp, ~50 000 in a gateway) goes into the collector's permanent
generation, so a full collection walks only what was made since. They
live as long as the process anyway; only a reference cycle among them
is never freed, and that is garbage the process would keep too.

Why: under the 20-device benchmark the webapp ran a full collection every
4-7 s, each 110-274 ms with the GIL held, so every request in flight
waited (API p99 ~200-450 ms); frozen, they took 11-32 ms (docs/SCALE.md).
"""

from __future__ import annotations

import gc

__all__ = ["freeze_startup_heap"]


def freeze_startup_heap() -> None:
    """Collects what start-up left as garbage, then freezes the rest."""
    gc.collect()
    gc.freeze()
