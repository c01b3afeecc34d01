"""The security tests share the bad-input tests' fixtures (tests/fuzz/conftest.py:
the webapp's ``web`` and the real ``served`` uvicorn app), loaded as
``fuzz_test_fixtures``, which the test modules import their helpers from."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_name = "fuzz_test_fixtures"
if _name not in sys.modules:
    _spec = importlib.util.spec_from_file_location(_name, Path(__file__).parents[1] / "fuzz" / "conftest.py")
    sys.modules[_name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules[_name])
_shared = sys.modules[_name]

cheap_argon2 = _shared.cheap_argon2
cheap_dummy_hash = _shared.cheap_dummy_hash
web = _shared.web
served = _shared.served
