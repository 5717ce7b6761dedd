"""Selenium in Debian's headless Chromium (chromium-driver), for the web app's and the report's browser
tests: the driver, the two screens a person uses (a phone, 390 × 844, and a desktop window, 1280 × 800),
the checks every page passes there, and where screenshots are kept as test artefacts — a folder outside
the checkout (``$CAUSALPLAN_TEST_ARTEFACTS``, else ``causalplan-test-artefacts`` in the system's temporary
folder), one subfolder a test, kept after the run."""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

#: The screens: name -> (width, height, a phone: the page's viewport meta tag applies).
SCREENS = {"phone": (390, 844, True), "desktop": (1280, 800, False)}


def artefacts(name: str) -> Path:
    """The folder for a test's screenshots, emptied first: outside the checkout, kept after the run."""
    base = Path(os.environ.get("CAUSALPLAN_TEST_ARTEFACTS") or Path(tempfile.gettempdir()) / "causalplan-test-artefacts")
    folder = base / re.sub(r"[^A-Za-z0-9_.-]+", "-", name)[:120]
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _which(*names: str) -> str | None:
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    return None


@contextmanager
def chromium(profile: Path) -> Iterator[Any]:
    """A headless Chromium driven by Selenium (skips the test when chromium or chromium-driver is missing)."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    binary = _which("chromium", "chromium-browser", "/usr/bin/chromium")
    driver_path = _which("chromedriver", "/usr/bin/chromedriver")
    if binary is None or driver_path is None:
        pytest.skip("chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)")
    options = Options()
    options.binary_location = binary
    options.page_load_strategy = "none"  # clicks return at once; the test waits for what it needs (a busy machine)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                "--window-size=1280,800", "--hide-scrollbars", f"--user-data-dir={profile}"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()


def screen(driver: Any, name: str, height: int | None = None) -> None:
    """Make the viewport one of :data:`SCREENS` (``height``: taller, to take a whole page in one screenshot)."""
    width, tall, mobile = SCREENS[name]
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height or tall, "deviceScaleFactor": 1, "mobile": mobile})


def loaded(driver: Any) -> bool:
    """A wait condition: the current document has finished loading (a script run during the swap may fail)."""
    from selenium.common.exceptions import WebDriverException

    try:
        return bool(driver.execute_script("return document.readyState") == "complete")
    except WebDriverException:
        return False


def no_overflow(driver: Any) -> None:
    """The document is no wider than the window (no sideways scrolling of the page)."""
    width, inner = driver.execute_script("return [document.documentElement.scrollWidth, window.innerWidth]")
    assert width <= inner, f"the page is {width} px wide in a {inner} px window ({driver.current_url})"


def whole_page_shot(driver: Any, name: str, path: Path, limit: int = 8000) -> None:
    """A screenshot of the whole page (the viewport made as tall as the document, up to ``limit`` px), then
    the screen as it was."""
    height = min(limit, int(driver.execute_script("return document.documentElement.scrollHeight")))
    screen(driver, name, height)
    assert driver.save_screenshot(str(path))
    screen(driver, name)


def contrast(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """WCAG 2 contrast ratio of two sRGB colours with channels in 0–255."""
    def lum(c: tuple[float, float, float]) -> float:
        lin = [x / 255 / 12.92 if x / 255 <= 0.04045 else ((x / 255 + 0.055) / 1.055) ** 2.4 for x in c]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    hi, lo = sorted((lum(a), lum(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)
