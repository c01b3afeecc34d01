"""Fixtures for the console's browser tests (helpers in console_harness.py).

- ``console``: one real stack for the whole session (``console_harness.Console``).
- ``browser``: Debian's chromium (``/usr/bin/chromium``, or ``$REHAP_CHROMIUM``)
  driven by Playwright for Python; no browser is ever downloaded. Where
  there is none (or the console is not bundled) the tests are skipped,
  saying so; in CI (``CI`` set, .ci/run installs chromium) they fail instead.
- ``page``: a fresh context (1280×800) signed in as the therapist.
"""

from __future__ import annotations

import os
from typing import Any, Iterator

import pytest

from console_harness import BUNDLE, Console, chromium_path, new_page, webapp_fixtures


def _missing(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI must run the browser tests: .ci/run installs chromium)")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def console(tmp_path_factory) -> Iterator[Console]:
    if webapp_fixtures.find_sim() is None:
        _missing("rehap-sim is not built (make device): the console tests drive it")
    c = Console(tmp_path_factory.mktemp("console"))
    yield c
    c.close()


@pytest.fixture(scope="module")  # not session: a live sync Playwright leaves its loop "running", and every later asyncio.run() in the session fails
def browser() -> Iterator[Any]:
    path = chromium_path()
    if path is None:
        _missing("no chromium here (apt-get install chromium, or set REHAP_CHROMIUM): browser tests skipped")
    if not BUNDLE.is_file():
        _missing("the console is not bundled (make console): browser tests skipped")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"])  # loopback only, even outside the netns
        yield browser
        browser.close()


@pytest.fixture
def page(browser, console) -> Iterator[Any]:
    p = new_page(browser, console)
    yield p
    assert p.errors == [], f"errors in the page: {p.errors}"
    p.context.close()


# the in-process webapp fixtures (TestClient, no Zenoh) for test_console_api.py
web = webapp_fixtures.web
therapist = webapp_fixtures.therapist
patient_id = webapp_fixtures.patient_id
cheap_argon2 = webapp_fixtures.cheap_argon2
