"""`rehap web` freezes what its start-up made before it serves (rehap_gateway/heap.py:
the collector's full passes then walk only what was made since)."""

from __future__ import annotations

import gc

import uvicorn

from rehap_routines.command_line import main


def test_rehap_web_freezes_the_loaded_app_before_it_serves(tmp_path, monkeypatch) -> None:
    seen: dict[str, object] = {}

    def serve(server: uvicorn.Server, sockets=None) -> None:
        app = server.config.loaded_app
        seen["frozen"] = gc.get_freeze_count()
        seen["app_collectable"] = any(o is app for o in gc.get_objects())  # a frozen object is not listed
        for listener in sockets or []:
            listener.close()

    monkeypatch.setattr(uvicorn.Server, "run", serve)
    gc.unfreeze()
    try:
        assert main(["web", "--no-zenoh", "--port", "0", "--db", f"sqlite:///{tmp_path}/web.sqlite3"]) == 0
    finally:
        gc.unfreeze()  # the rest of the test session collects as usual
    assert seen["frozen"] and seen["app_collectable"] is False
