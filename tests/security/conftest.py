"""The security tests share the bad-input tests' fixtures (tests/fuzz/conftest.py:
the webapp's ``web`` and the real ``served`` uvicorn app), loaded as
``fuzz_test_fixtures``, which the test modules import their helpers from."""

from __future__ import annotations

from pathlib import Path

from support.modules import load_module

_shared = load_module("fuzz_test_fixtures", Path(__file__).parents[1] / "fuzz" / "conftest.py")

cheap_argon2 = _shared.cheap_argon2
cheap_dummy_hash = _shared.cheap_dummy_hash
web = _shared.web
served = _shared.served
