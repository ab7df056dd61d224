"""Shared fixtures: a headless Chromium for the tests that load the HTML reports.

:func:`chromium_path` finds Debian's ``chromium`` (or another Chromium on ``PATH``). When
there is none and the tests run as root with ``apt-get`` (a fresh CI machine), the session
installs Debian's ``chromium`` package (``apt-get install -y -q chromium``, after ``apt-get
update`` if the first try finds no package). Otherwise the browser tests are skipped with
the reason, except where ``FTC_REQUIRE_BROWSER=1`` (``.ci/run`` sets it): there a missing
browser fails them. Playwright (a test dependency) drives the browser; its own browser
download (``playwright install``) is never used.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

#: Where Debian's package puts the browser, then names to look for on PATH.
CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser")
#: The launch options the machine notes give for a closed network and a root user.
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


def find_chromium() -> str | None:
    """The first Chromium executable found, or None."""
    for c in CHROMIUM_CANDIDATES:
        p = c if os.path.isabs(c) else shutil.which(c)
        if p and os.access(p, os.X_OK):
            return p
    return None


def _apt_install() -> str:
    """Install Debian's chromium; what apt said when it failed ('' on success)."""
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    cmd = ["apt-get", "install", "-y", "-q", "chromium"]  # its fonts come as recommends
    out = ""
    for update in (False, True):
        if update:
            subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True,
                           timeout=600, check=False)  # fmt: skip
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        if proc.returncode == 0:
            return ""
        lines = (proc.stderr or proc.stdout or "").strip().splitlines()
        out = lines[-1] if lines else ""
    return out or "apt-get failed"


def _unavailable(reason: str) -> None:
    if os.environ.get("FTC_REQUIRE_BROWSER") == "1":
        pytest.fail(f"FTC_REQUIRE_BROWSER=1 but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def chromium_path() -> str:
    """A Chromium executable, installed from Debian when it is missing and we may."""
    found = find_chromium()
    if found:
        return found
    if hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
        why = _apt_install()
        found = find_chromium()
        if found:
            return found
        _unavailable(f"no Chromium, and 'apt-get install chromium' failed: {why}")
    _unavailable(
        "no Chromium found (install Debian's 'chromium' package, or run the tests as root "
        "with apt-get so that they install it)"
    )
    raise AssertionError("unreachable")


@pytest.fixture(scope="session")
def browser_context(chromium_path: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """One headless Chromium for the session (a fresh user data directory), as a
    Playwright browser context; pages are opened per test."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # a test dependency: missing means a broken install
        _unavailable(f"playwright is not importable ({exc})")
        raise
    profile: Path = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile),
            executable_path=chromium_path,
            headless=True,
            args=list(CHROMIUM_ARGS),
            viewport={"width": 1280, "height": 900},
            offline=True,
        )
        try:
            yield ctx
        finally:
            ctx.close()
