"""`causalplan serve` in a real headless Chromium (Selenium with Debian's chromium-driver): a wall-lamp
session clicked through to success; the screenshot of a step is the README's docs/img/serve.png."""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
uvicorn = pytest.importorskip("uvicorn")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
from selenium.common.exceptions import StaleElementReferenceException, WebDriverException  # noqa: E402
from selenium.webdriver.chrome.options import Options  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as ec  # noqa: E402
from selenium.webdriver.support.select import Select  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

from causalplan.assist import AssistStore  # noqa: E402
from causalplan.assist.web import create_app  # noqa: E402

SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "serve.png"
#: The LLM's answers (llm+hcm with the scripted backend: the page shows the case and the LLM's reason).
ANSWERS = Path(__file__).with_name("wall_lamp_answers.json")


def _gone(element: Any) -> Any:
    """A wait condition: `element`'s document has been replaced (the form's POST was answered).

    Selenium's ``staleness_of`` only counts ``StaleElementReferenceException``; while Chromium swaps
    documents, chromedriver can instead answer "unknown error: unhandled inspector error: Node with given
    id does not belong to the document" (CI, stop 15), which means the same thing and is counted here.
    Any other error still fails the test."""

    def predicate(_driver: Any) -> bool:
        try:
            element.is_enabled()
        except StaleElementReferenceException:
            return True
        except WebDriverException as e:
            if "does not belong to the document" in str(e.msg or ""):
                return True
            raise
        return False

    return predicate


def _loaded(driver: Any) -> bool:
    """A wait condition: the current document has finished loading (a script run during the swap may fail)."""
    try:
        return bool(driver.execute_script("return document.readyState") == "complete")
    except WebDriverException:
        return False


def _which(*names: str) -> str | None:
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """The app on 127.0.0.1, on a free port, in a thread."""
    store = tmp_path / "assist.sqlite"
    app = create_app(str(store), files=[ANSWERS.parent])  # the form names the scripted answers file
    config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="off")
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.05)
    port = srv.servers[0].sockets[0].getsockname()[1]
    yield f"http://127.0.0.1:{port}", store
    srv.should_exit = True
    thread.join(10)


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    chromium = _which("chromium", "chromium-browser", "/usr/bin/chromium")
    driver_path = _which("chromedriver", "/usr/bin/chromedriver")
    if chromium is None or driver_path is None:
        pytest.skip("chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)")
    options = Options()
    options.binary_location = chromium
    options.page_load_strategy = "none"  # clicks return at once; the test waits for what it needs (robust on a busy machine)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                "--window-size=880,1040", "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()


def test_a_wall_lamp_session_in_chromium(server: tuple[str, Path], browser: Any) -> None:
    url, store = server
    d = browser
    wait = WebDriverWait(d, 30)
    d.get(url + "/")
    wait.until(ec.element_to_be_clickable((By.ID, "start")))
    Select(d.find_element(By.ID, "object")).select_by_value("wall_lamp")
    Select(d.find_element(By.ID, "task")).select_by_value("troubleshooting")
    Select(d.find_element(By.ID, "planner")).select_by_value("llm+hcm")
    d.find_element(By.ID, "llm").send_keys(f"scripted:{ANSWERS}")
    seed = d.find_element(By.ID, "seed")
    seed.clear()
    seed.send_keys("1")
    start = d.find_element(By.ID, "start")
    start.click()
    wait.until(_gone(start))

    def click(key: str) -> None:
        button = wait.until(ec.element_to_be_clickable((By.ID, f"answer-{key}")))
        button.click()
        wait.until(_gone(button))
        wait.until(_loaded)

    suggestion = wait.until(ec.visibility_of_element_located((By.ID, "suggestion")))
    assert suggestion.text == "Replace the Lightbulb."
    assert "the causal model agrees (case 3)" in d.find_element(By.ID, "reason").text
    click("n")
    assert "(case 2): its belief rose from 0.10 to 0.40" in d.find_element(By.ID, "reason").text
    click("n")
    suggestion = wait.until(ec.visibility_of_element_located((By.ID, "suggestion")))
    assert suggestion.text.startswith("Inspect the Lightbulb and the Cord")
    assert "a loose contact there cuts the power" in d.find_element(By.ID, "reason").text
    fills = d.find_elements(By.CSS_SELECTOR, "#belief .fill")
    widths = [f.size["width"] for f in fills]
    assert len(widths) == 8 and widths[0] > 5 * widths[-1] > 0  # 0.9 against 0.1: the bars are drawn
    assert len(d.find_elements(By.CSS_SELECTOR, "#history tbody tr")) == 2
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    assert d.save_screenshot(str(SCREENSHOT))
    click("y")
    result = wait.until(ec.visibility_of_element_located((By.ID, "result")))
    assert result.text.startswith("Solved in 3 steps: the fault was Lightbulb-Cord.")
    assert d.find_element(By.ID, "state").get_attribute("data-status") == "solved"
    assert AssistStore(store).session(1).status == "solved"
    assert SCREENSHOT.stat().st_size < 200_000


class _Element:
    """An element whose ``is_enabled`` answers as chromedriver does at some moment of a navigation."""

    def __init__(self, error: Exception | None) -> None:
        self.error = error

    def is_enabled(self) -> bool:
        if self.error is not None:
            raise self.error
        return True


def test_the_wait_for_a_new_page_counts_chromedrivers_inspector_error_as_gone() -> None:
    inspector = WebDriverException('unknown error: unhandled inspector error: {"code":-32000,"message":"Node with '
                                   'given id does not belong to the document"}')
    assert _gone(_Element(inspector))(None) is True  # what failed CI at stop 15 with staleness_of
    assert _gone(_Element(StaleElementReferenceException("stale")))(None) is True
    assert _gone(_Element(None))(None) is False
    with pytest.raises(WebDriverException, match="chrome not reachable"):
        _gone(_Element(WebDriverException("chrome not reachable")))(None)
