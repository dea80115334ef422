"""A real headless Chromium for the replay page: ``mapper-pbt bench render`` and tests/world/test_replay_page.py.

    with chromium() as driver:                      # selenium WebDriver over Debian's chromedriver
        open_page(driver, "episode.html")           # waits for window.replay.ready; the page's errors raise
        driver.execute_script("return window.replay.step")
        console_errors(driver)                      # SEVERE console entries since the last call

Chromium is started with a fresh ``--user-data-dir`` and without anything that reaches the network (no
first-run, background networking, component updates, sync or QUIC). It needs the ``chromium`` and
``chromium-driver`` packages (``.ci/run`` installs them) and selenium (the ``dev`` extra); a missing one is a
:class:`BrowserError` naming it.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .errors import MapperError

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,1000")


class BrowserError(MapperError):
    """Chromium, chromedriver or selenium is missing, or the page failed in the browser."""


def _binary(*names: str) -> str:
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    raise BrowserError(f"{names[0]}: not found on PATH; expected Debian's chromium and chromium-driver packages "
                       "(apt-get install -y chromium chromium-driver)")


@contextlib.contextmanager
def chromium(width: int = 1400, height: int = 1000) -> Iterator[Any]:
    """A headless Chromium WebDriver (module doc), quit and its profile removed on exit."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise BrowserError("selenium is not installed; expected the dev extra (pip install -e .[dev])") from None
    browser, driver_path = _binary("chromium", "chromium-browser"), _binary("chromedriver")
    profile = tempfile.mkdtemp(prefix="mapper-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in FLAGS:
        options.add_argument(flag if not flag.startswith("--window-size") else f"--window-size={width},{height}")
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=options)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def console_errors(driver: Any) -> list[str]:
    """The browser console's SEVERE entries since the last call."""
    return [entry["message"] for entry in driver.get_log("browser") if entry.get("level") == "SEVERE"]


def open_page(driver: Any, path: str | Path, timeout_s: float = 60.0) -> None:
    """Load the replay page at ``path`` and wait until it has decoded its episode (``window.replay.ready``);
    a BrowserError with the page's errors if it fails or does not get there in ``timeout_s``."""
    driver.get(Path(path).resolve().as_uri())
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = driver.execute_script("return window.replay ? [window.replay.ready, window.replay.errors] : null")
        if state is not None and state[1]:
            raise BrowserError(f"replay page {str(path)!r}: {state[1][0]}")
        if state is not None and state[0]:
            return
        time.sleep(0.05)
    raise BrowserError(f"replay page {str(path)!r}: not ready after {timeout_s:.0f} s; console: "
                       f"{console_errors(driver)}")
