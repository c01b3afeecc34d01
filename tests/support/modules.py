"""Loading a test file as a module by its path, once.

Several test directories share another's fixtures and helpers (its
``conftest.py`` or harness) without being a package; two files called
``conftest`` cannot both be imported by that name, so each is loaded under a
name of its own, once per session.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["load_module"]


def load_module(name: str, path: Path) -> ModuleType:
    """The file at ``path`` as module ``name`` (loaded on first use, then the same module)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {path} as {name}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
