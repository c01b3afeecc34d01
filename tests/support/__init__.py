"""Helpers the tests and the benchmarks share (importable as ``support``: tests/conftest.py puts tests/ on sys.path)."""
