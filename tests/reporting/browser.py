"""Open an HTML page in headless Chromium and check it loads: every ``<img>`` decoded
(``naturalWidth > 0``) and no error in the console.

Uses Debian's ``chromium`` and ``chromium-driver`` through Selenium with both paths given
explicitly, so Selenium Manager never runs (it would try to download a driver and a browser,
which fails offline). ``scripts/test.sh`` installs the two packages when run as root; elsewhere
:func:`assert_page_loads` skips the calling test with the reason.

Usage from any test::

    from tests.reporting.browser import assert_page_loads

    def test_my_page_in_a_browser(tmp_path):
        assert_page_loads(write_my_page(tmp_path))
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

CHROMEDRIVER = os.environ.get("AUTOBIOPSY_CHROMEDRIVER", "/usr/bin/chromedriver")
CHROMIUM = os.environ.get("AUTOBIOPSY_CHROMIUM", "/usr/bin/chromium")


def unavailable() -> str | None:
    """Why the browser check cannot run here (None when it can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    for path, pkg in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            return (f"{path} not found: install Debian's {pkg} (scripts/test.sh does it when "
                    "run as root: apt-get install -y chromium chromium-driver)")
    return None


@dataclass
class PageLoad:
    """What the browser saw: per image its ``alt`` and ``naturalWidth`` × ``naturalHeight``,
    and the console's entries at level SEVERE (errors)."""

    title: str
    images: list[tuple[str, int, int]]
    console_errors: list[str]


def load_page(path: str | Path, timeout_s: float = 30.0) -> PageLoad:
    """Open ``path`` (file://) in headless Chromium and read its images and console errors.

    Raises:
        pytest.skip.Exception: the browser is not available (see :func:`unavailable`).
    """
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    profile_dir = tempfile.mkdtemp(prefix="autobiopsy-chromium-")
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-extensions", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", f"--user-data-dir={profile_dir}",
                "--host-resolver-rules=MAP * ~NOTFOUND"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(executable_path=CHROMEDRIVER, log_output=os.devnull)
    driver = webdriver.Chrome(options=opts, service=service)
    try:
        driver.set_page_load_timeout(timeout_s)
        driver.get(Path(path).resolve().as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map("
            "i => [i.alt, i.complete ? i.naturalWidth : 0, i.complete ? i.naturalHeight : 0]);")
        errors = [f"{e.get('source', '')}: {e.get('message', '')}"
                  for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
        return PageLoad(driver.title, [(str(a), int(w), int(h)) for a, w, h in images], errors)
    finally:
        driver.quit()
        shutil.rmtree(profile_dir, ignore_errors=True)


def assert_page_loads(path: str | Path, min_images: int = 1) -> PageLoad:
    """Assert the page at ``path`` opens in headless Chromium with at least ``min_images``
    images, every one decoded (``naturalWidth > 0``), and no console error. Skips the calling
    test when the browser is not installed. Returns what the browser saw."""
    seen = load_page(path)
    broken = [alt for alt, w, _ in seen.images if w <= 0]
    assert not broken, f"{path}: images that did not load: {broken}"
    assert len(seen.images) >= min_images, \
        f"{path}: {len(seen.images)} image(s), expected at least {min_images}"
    assert not seen.console_errors, f"{path}: console errors: {seen.console_errors}"
    return seen
