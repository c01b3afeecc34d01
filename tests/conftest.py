"""Puts tests/ on sys.path, so every test (and conftest) can import the shared
helpers as ``support`` (tests/support/), whatever directory pytest starts in."""

import sys
from pathlib import Path

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)
