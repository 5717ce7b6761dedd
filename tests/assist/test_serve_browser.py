"""`causalplan serve` in a real headless Chromium (Selenium with Debian's chromium-driver): a wall-lamp
session clicked through to success at desktop size (1280 × 800) and one at phone size (390 × 844) with
the working state, the keys, skip-then-offered-again, the finished page and Back; the document is
never wider than the window. The screenshots of a step are the docs' docs/img/serve.png,
docs/img/serve-phone.png and docs/img/serve-working.png: written there only with
``CAUSALPLAN_UPDATE_SCREENSHOTS=1`` (a test run leaves the checkout as it was), else to a temporary folder."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
uvicorn = pytest.importorskip("uvicorn")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
from selenium.common.exceptions import StaleElementReferenceException, WebDriverException  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as ec  # noqa: E402
from selenium.webdriver.support.select import Select  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402
from serve_helpers import GATE, GatedGreedy, serving  # noqa: E402

from browser_helpers import chromium, loaded, no_overflow  # noqa: E402
from causalplan.assist import AssistStore  # noqa: E402
from causalplan.planners.options import GreedyOptions  # noqa: E402
from causalplan.planners.registry import register_planner  # noqa: E402

#: The docs' screenshots, retaken by ``CAUSALPLAN_UPDATE_SCREENSHOTS=1 pytest tests/assist/test_serve_browser.py``.
DOCS_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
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


@pytest.fixture
def img(tmp_path: Path) -> Path:
    """Where the screenshots go: docs/img only when asked (``CAUSALPLAN_UPDATE_SCREENSHOTS=1``)."""
    if os.environ.get("CAUSALPLAN_UPDATE_SCREENSHOTS") == "1":
        return DOCS_IMG
    folder = tmp_path / "img"
    folder.mkdir()
    return folder


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """The app on 127.0.0.1, on a free port, in a thread."""
    store = tmp_path / "assist.sqlite"
    with serving(store, files=[ANSWERS.parent]) as url:  # the form names the scripted answers file
        yield url, store


def _size(driver: Any, width: int, height: int, mobile: bool) -> None:
    """The page's viewport, as a phone (``mobile``: the page's viewport meta tag applies) or a desktop window."""
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": mobile})


_no_overflow = no_overflow
_loaded = loaded


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    with chromium(tmp_path / "profile") as driver:
        yield driver


def _start(d: Any, wait: Any, url: str, planner: str, seed: str, llm: str = "") -> None:
    """What a person picks (the object, what is wrong), then the researcher settings, one click away."""
    d.get(url + "/")
    wait.until(ec.element_to_be_clickable((By.ID, "start")))
    Select(d.find_element(By.ID, "object")).select_by_value("wall_lamp")
    d.find_element(By.ID, "task-troubleshooting").click()
    d.find_element(By.CSS_SELECTOR, "#settings summary").click()
    Select(d.find_element(By.ID, "planner")).select_by_value(planner)
    if llm:
        d.find_element(By.ID, "llm").send_keys(llm)
    box = d.find_element(By.ID, "seed")
    box.clear()
    box.send_keys(seed)
    start = d.find_element(By.ID, "start")
    start.click()
    wait.until(_gone(start))


def _working_text(d: Any) -> str | None:
    """The working line's text, if the page shows one (None while the document is being swapped)."""
    try:
        text: str | None = d.execute_script("const w = document.getElementById('working'); return w && w.textContent")
    except WebDriverException:
        return None
    return text


def _suggestion(d: Any, wait: Any, step: int) -> str:
    """The suggestion of step ``step``, once its page is shown (after the working page, if any)."""
    wait.until(lambda _: d.execute_script(
        "const s = document.getElementById('state'); return s && s.dataset.step") == str(step))
    text: str = wait.until(ec.visibility_of_element_located((By.ID, "suggestion"))).text
    return text


def test_a_wall_lamp_session_in_chromium(server: tuple[str, Path], browser: Any, img: Path) -> None:
    url, store = server
    screenshot, phone_screenshot = img / "serve.png", img / "serve-phone.png"
    d = browser
    wait = WebDriverWait(d, 60)
    _size(d, 1280, 800, mobile=False)
    _start(d, wait, url, "llm+hcm", "1", llm=f"scripted:{ANSWERS}")

    def click(key: str) -> None:
        button = wait.until(ec.element_to_be_clickable((By.ID, f"answer-{key}")))
        button.click()
        wait.until(_gone(button))
        wait.until(_loaded)

    assert _suggestion(d, wait, 1) == "Replace the Lightbulb."
    reason = d.find_element(By.ID, "reason").text
    assert "The LLM suggested it, and the causal model agrees" in reason and "case" not in reason
    d.find_element(By.CSS_SELECTOR, "#details summary").click()
    assert "(case 3)" in d.find_element(By.ID, "explain").text  # the paper's terms: in the details
    _no_overflow(d)
    click("n")
    _suggestion(d, wait, 2)
    reason = d.find_element(By.ID, "reason").text
    assert 'The LLM suggested "Replace the Backplate"' in reason and "backplate holds" not in reason  # not its reason
    click("n")
    assert _suggestion(d, wait, 3).startswith("Inspect the Lightbulb and the Cord")
    assert "a loose contact there cuts the power" in d.find_element(By.ID, "reason").text
    fills = d.find_elements(By.CSS_SELECTOR, "#likely .fill")
    widths = [f.size["width"] for f in fills]
    assert len(widths) == 8 and widths[0] > 5 * widths[-1] > 0  # 0.9 against 0.1: the bars are drawn
    assert len(d.find_elements(By.CSS_SELECTOR, "#history tbody tr")) == 2
    _no_overflow(d)
    assert d.save_screenshot(str(screenshot))
    _size(d, 390, 844, mobile=True)  # the same step on a phone
    wait.until(lambda _: d.execute_script("return window.innerWidth") == 390)
    _no_overflow(d)
    assert d.save_screenshot(str(phone_screenshot))
    _size(d, 1280, 800, mobile=False)
    click("y")
    result = wait.until(ec.visibility_of_element_located((By.ID, "result")))
    assert result.text == "Solved in 3 steps: the fault was the Lightbulb–Cord joint."
    assert d.find_element(By.ID, "state").get_attribute("data-status") == "solved"
    assert AssistStore(store).session(1).status == "solved"
    assert screenshot.stat().st_size < 200_000 and phone_screenshot.stat().st_size < 200_000


def test_a_wall_lamp_session_at_phone_size(server: tuple[str, Path], browser: Any, img: Path) -> None:
    """390 × 844: the working state while the planner works, the keys, a skip offered again once nothing
    more likely is left, the finished page (the summary once, the fault, no bars), Back, and no page wider
    than the phone."""
    register_planner("gated-greedy", GatedGreedy, options=GreedyOptions)  # **options: declared, not read from the signature
    url, store = server
    d = browser
    wait = WebDriverWait(d, 60)
    _size(d, 390, 844, mobile=True)
    GATE.clear()  # the first step waits: the page must say it is working, and keep the time
    try:
        _start(d, wait, url, "gated-greedy", "3")
        # the start's working page, then (the session stored) the step's: the same working line
        wait.until(lambda _: "Planning step 1" in (_working_text(d) or ""))
        assert d.current_url == url + "/sessions/1"
        first = d.find_element(By.ID, "elapsed").text
        wait.until(lambda _: d.find_element(By.ID, "elapsed").text != first)  # it updates while it works
        _no_overflow(d)
        _size(d, 390, 300, mobile=True)
        assert d.save_screenshot(str(img / "serve-working.png"))
        _size(d, 390, 844, mobile=True)
    finally:
        GATE.set()
    skipped = _suggestion(d, wait, 1)  # the working page turned into the step by itself
    assert skipped == "Replace the Cord."
    _no_overflow(d)

    def key(k: str, step: int) -> str:
        d.find_element(By.TAG_NAME, "body").send_keys(k)
        return _suggestion(d, wait, step)

    second = key("s", 2)  # skip, with the s key
    assert second != skipped
    d.find_element(By.ID, "answer-n").click()
    third = _suggestion(d, wait, 3)
    assert third not in (skipped, second)
    again = key("n", 4)
    assert again == skipped  # offered again: nothing left is as likely as the Cord was
    assert "You skipped this step earlier" in d.find_element(By.ID, "reason").text
    _no_overflow(d)
    d.find_element(By.TAG_NAME, "body").send_keys("y")
    result = wait.until(ec.visibility_of_element_located((By.ID, "result")))
    assert result.text == "Solved in 3 steps (and 1 skip): the fault was the Cord."
    body = d.find_element(By.TAG_NAME, "body").text
    assert body.count("Solved in") == 1 and not d.find_elements(By.ID, "likely")  # once; no bars of other causes
    resume = d.find_element(By.ID, "resume").text
    assert f"--store {store}" in resume.replace("\n", "")
    _no_overflow(d)
    d.back()  # the answers replaced the page: Back leaves the session for the start page
    wait.until(lambda _: d.current_url.rstrip("/") == url)
    wait.until(ec.visibility_of_element_located((By.ID, "sessions")))
    _no_overflow(d)  # the sessions table made it 640 px wide
    d.get(url + "/sessions/1/nothing")
    back = wait.until(ec.visibility_of_element_located((By.ID, "back")))
    assert back.get_attribute("href").rstrip("/") == url
    assert AssistStore(store).session(1).status == "solved"
    assert (img / "serve-working.png").stat().st_size < 100_000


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
