"""`causalplan serve` as a person meets it, in headless Chromium on a phone (390 × 844) and a desktop window
(1280 × 800): a start page that asks what the object is and what is wrong (the researcher settings one
click away, the causal model's "did you mean"), a working page that says only what is done, the step and
the answer kept on screen while the next step is planned, bars drawn to 100 % with whole labels, ties shown
as ties, a cause skipped twice kept as "not now", "why" in plain words, and every cell of a session's row a
link. Screenshots are kept as test artefacts (:func:`browser_helpers.artefacts`)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
from selenium.common.exceptions import WebDriverException
from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions as ec
from selenium.webdriver.support.select import Select
from selenium.webdriver.support.ui import WebDriverWait
from serve_helpers import GATE, START_GATE, GatedGreedy, held, serving

from browser_helpers import SCREENS, artefacts, chromium, loaded, no_overflow, screen, whole_page_shot
from causalplan.assist import AssistStore, create_session
from causalplan.planners.options import GreedyOptions
from causalplan.planners.registry import register_planner

#: The paper's words, and its names for things, that the page's plain text does not use.
JARGON = re.compile(r"\bcase \d|\bbelief\b|\battributes?\b|ok-but-overridden|Replace\(|Backplate-Lamp_body|Lamp_body")


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    with chromium(tmp_path / "profile") as driver:
        yield driver


def _text(d: Any, ident: str) -> str:
    try:
        text: str = d.execute_script(f"const e = document.getElementById('{ident}'); return e ? e.innerText : ''")
    except WebDriverException:
        return ""
    return " ".join(text.split())


def _step(d: Any, wait: Any, n: int) -> str:
    """The suggestion of step ``n``, once its page is shown."""
    wait.until(lambda _: d.execute_script(
        "const s = document.getElementById('state'); return s && s.dataset.step && document.getElementById('suggestion')"
        " ? s.dataset.step : ''") == str(n))
    wait.until(loaded)
    return _text(d, "suggestion")


def _bars(d: Any) -> list[dict[str, Any]]:
    """Each cause's bar: its label as shown, the % printed, the fill's share of the track, whether the label is cut."""
    rows: list[dict[str, Any]] = d.execute_script("""
      return [...document.querySelectorAll('#likely .bar')].map(b => {
        const label = b.querySelector('.label'), fill = b.querySelector('.fill'), track = b.querySelector('.track');
        const r = label.getBoundingClientRect();
        return {label: label.innerText.replace(/\\s+/g, ' ').trim(), value: parseInt(b.querySelector('.value').innerText),
                share: fill.getBoundingClientRect().width / track.getBoundingClientRect().width,
                cut: label.scrollWidth > label.clientWidth + 1 || r.right > window.innerWidth + 0.5};
      });""")
    return rows


def _answer(d: Any, wait: Any, key: str) -> None:
    button = wait.until(ec.element_to_be_clickable((By.ID, f"answer-{key}")))
    button.click()


@pytest.fixture
def site(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """The app on a free port, with the gated planner registered (gates open)."""
    register_planner("gated-greedy", GatedGreedy, options=GreedyOptions)
    GATE.set()
    START_GATE.set()
    store = tmp_path / "assist.sqlite"
    with serving(store) as url:
        yield url, store


def _played(store: Path, answers: str, planner: str = "greedy") -> None:
    """A wall-lamp session (seed 1) answered ``answers`` through the store, as a terminal would."""
    session = create_session(AssistStore(store), "wall_lamp", "troubleshooting", planner, seed=1)
    for key in answers:
        session.suggest()
        session.answer(key)
    session.suggest()


def _open_step(d: Any, wait: Any, where: str, url: str, n: int) -> str:
    screen(d, where)
    d.get(f"{url}/sessions/1")
    return _step(d, wait, n)


def _start_page(d: Any, where: str, url: str, planner: str | None = None) -> Any:
    """The start page on screen ``where`` (with ``planner``: the researcher settings opened, it chosen); a wait."""
    wait = WebDriverWait(d, 60)
    screen(d, where)
    d.get(url + "/")
    wait.until(ec.element_to_be_clickable((By.ID, "start")))
    if planner is not None:
        d.find_element(By.CSS_SELECTOR, "#settings summary").click()
        Select(d.find_element(By.ID, "planner")).select_by_value(planner)
        d.find_element(By.ID, "seed").send_keys("1")
    return wait


@pytest.mark.parametrize("where", list(SCREENS))
def test_the_start_page_asks_what_it_is_and_what_is_wrong(where: str, site: tuple[str, Path], browser: Any) -> None:
    """It was a researcher's form (planner, `openai:MODEL`, crowd#K, seed, store path) first."""
    url, _ = site
    d = browser
    _start_page(d, where, url)
    names = [o.text for o in Select(d.find_element(By.ID, "object")).options]
    assert "wall lamp" in names and not [n for n in names if "_" in n or "(" in n], names
    assert _text(d, "problem") == "No light is being produced"
    assert "Nothing is broken: assemble it" in _text(d, "wrong")
    shown = [i for i in ("planner", "llm", "causal_model", "seed") if d.find_element(By.ID, i).is_displayed()]
    assert not shown, f"researcher settings on the first page: {shown}"
    Select(d.find_element(By.ID, "object")).select_by_value("bicycle")
    assert _text(d, "problem") == "Back wheel not spinning"  # the object's own words
    no_overflow(d)
    whole_page_shot(d, where, artefacts(f"serve-start-{where}") / "start.png")
    d.find_element(By.CSS_SELECTOR, "#settings summary").click()  # one click away
    assert all(d.find_element(By.ID, i).is_displayed() for i in ("planner", "llm", "causal_model", "seed"))


@pytest.mark.parametrize("where", list(SCREENS))
def test_a_mistyped_causal_model_gets_did_you_mean(where: str, site: tuple[str, Path], browser: Any) -> None:
    url, _ = site
    d = browser
    wait = _start_page(d, where, url, "greedy")
    box = d.find_element(By.ID, "causal_model")
    box.clear()
    box.send_keys("expret")
    d.find_element(By.ID, "start").click()
    wait.until(lambda _: _text(d, "error"))
    assert "no troubleshooting causal model named 'expret' (did you mean 'expert'?)" in _text(d, "error")
    assert d.find_element(By.ID, "causal_model").is_displayed()  # the settings stay open with the error
    no_overflow(d)
    assert d.save_screenshot(str(artefacts(f"serve-did-you-mean-{where}") / "error.png"))


@pytest.mark.parametrize("where", list(SCREENS))
def test_the_starts_working_page_says_only_what_is_done(where: str, site: tuple[str, Path], browser: Any) -> None:
    """It said "an LLM causal model is asked for first" for the expert causal model."""
    url, _ = site
    d = browser
    wait = _start_page(d, where, url, "gated-greedy")
    with held(START_GATE):  # the start waits: its working page is on the screen
        d.find_element(By.ID, "start").click()
        wait.until(lambda _: "/starts/" in d.current_url and _text(d, "working"))
        working = _text(d, "state")
        assert "the planner is loaded" in working and "LLM" not in working, working
        no_overflow(d)
        assert d.save_screenshot(str(artefacts(f"serve-starting-{where}") / "starting.png"))
    assert _step(d, wait, 1) == "Replace the Lightbulb."


@pytest.mark.parametrize("where", list(SCREENS))
def test_bars_are_drawn_to_100_percent_with_whole_labels_and_ties_as_ties(where: str, site: tuple[str, Path],
                                                                         browser: Any) -> None:
    """24 % drew a full bar (scaled to the top cause); `Backplate–Lamp b…` on a phone; the list ranked the
    joint's 27 % above the Lightbulb's 26 % while the step said "Replace the Lightbulb"."""
    url, store = site
    _played(store, "")
    d, wait = browser, WebDriverWait(browser, 60)
    assert _open_step(d, wait, where, url, 1) == "Replace the Lightbulb."
    no_overflow(d)
    bars = _bars(d)
    assert not [b for b in bars if b["cut"]], bars  # whole labels, wrapped (a phone cut them)
    assert "Backplate–Lamp body joint" in [b["label"] for b in bars]
    assert not [b for b in bars if abs(b["share"] - b["value"] / 100) >= 0.015], bars  # to 100 %, not to the top
    assert [b["label"] for b in bars[:3]] == ["Lightbulb", "Lightbulb–Cord joint", "Cord"]
    assert [b["value"] for b in bars[:3]] == [26, 26, 26] and bars[3]["value"] == 3
    assert ("Equally likely causes: the Lightbulb, the Lightbulb–Cord joint and the Cord (26 % each); this one comes "
            "first because") in _text(d, "reason")
    d.find_element(By.CSS_SELECTOR, "#why-box summary").click()  # "why" in plain words
    why = _text(d, "why")
    assert "What it does: the Lightbulb generates light." in why and not JARGON.findall(why), why
    d.find_element(By.CSS_SELECTOR, "#details summary").click()  # the paper's terms in the details
    assert "(0.90)" in _text(d, "explain")
    whole_page_shot(d, where, artefacts(f"serve-bars-{where}") / "step-1.png")


@pytest.mark.parametrize("where", list(SCREENS))
def test_the_answer_stays_on_screen_while_the_next_step_is_planned(where: str, site: tuple[str, Path],
                                                                 browser: Any) -> None:
    """The first answer took 9–19 s behind a page that no longer showed what was answered."""
    url, store = site
    _played(store, "", planner="gated-greedy")
    d, wait = browser, WebDriverWait(browser, 60)
    assert _open_step(d, wait, where, url, 1) == "Replace the Lightbulb."
    with held(GATE):  # the next step waits: the working page is on the screen
        _answer(d, wait, "n")
        wait.until(lambda _: _text(d, "working"))
        assert _text(d, "answered") == "Step 1: Replace the Lightbulb. Your answer: did not work"
        assert "Planning step 2" in _text(d, "working") and re.search(r"\d+\.\d s", _text(d, "working"))
        no_overflow(d)
        assert d.save_screenshot(str(artefacts(f"serve-planning-{where}") / "planning-step-2.png"))
    assert _step(d, wait, 2) == "Replace the Cord."


@pytest.mark.parametrize("where", list(SCREENS))
def test_a_cause_skipped_twice_stays_listed_as_not_now(where: str, site: tuple[str, Path], browser: Any) -> None:
    """Skipped twice, it vanished from "Most likely causes" as if ruled out, and the others jumped."""
    url, store = site
    _played(store, "nsn")  # the Lightbulb fails, the Cord is skipped, the joint fails: the Cord is offered again
    d, wait = browser, WebDriverWait(browser, 60)
    assert _open_step(d, wait, where, url, 4) == "Replace the Cord."
    before = {b["label"]: b["value"] for b in _bars(d)}
    assert before["Cord (skipped for now)"] == 57
    _answer(d, wait, "s")  # not now, again
    _step(d, wait, 5)
    after = {b["label"]: b["value"] for b in _bars(d)}
    assert after["Cord (skipped twice)"] == 57, after  # still listed, at its share: it was not ruled out
    same = [k for k in after if k in before]
    assert len(same) >= 6 and all(after[k] == before[k] for k in same), (before, after)  # nobody jumped
    assert list(after)[-1] == "Cord (skipped twice)"  # after the causes still to try
    no_overflow(d)
    whole_page_shot(d, where, artefacts(f"serve-skipped-twice-{where}") / "step-5.png")
    _answer(d, wait, "y")
    wait.until(lambda _: _text(d, "result"))
    assert _text(d, "result") == "Solved in 3 steps (and 2 skips): the fault was the Backplate. Skipped: Replace the Cord."


@pytest.mark.parametrize("where", list(SCREENS))
def test_every_cell_of_a_sessions_row_is_a_way_into_it(where: str, site: tuple[str, Path], browser: Any) -> None:
    """On a phone only the session id was a tap target."""
    url, store = site
    _played(store, "n")
    d, wait = browser, WebDriverWait(browser, 60)
    screen(d, where)
    d.get(url + "/")
    wait.until(ec.visibility_of_element_located((By.ID, "sessions")))
    no_overflow(d)
    targets = d.execute_script("""
      return [...document.querySelectorAll('#sessions tbody tr:first-child td')].filter(td => td.offsetParent)
        .map(td => { const r = td.getBoundingClientRect();
          const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
          const a = hit && hit.closest('a'); return [td.innerText, a ? a.getAttribute('href') : null, r.height]; });""")
    assert len(targets) >= (4 if where == "phone" else 7), targets
    assert all(href == "/sessions/1" for _, href, _ in targets), targets
    assert all(height >= 32 for _, _, height in targets), targets  # a finger's worth
    assert d.save_screenshot(str(artefacts(f"serve-sessions-{where}") / "sessions.png"))


def test_the_starts_working_page_names_an_llm_only_for_an_llm_causal_model() -> None:
    from causalplan.assist.web import start_note

    assert "LLM" not in start_note({"causal_model": "expert"}) and "LLM" not in start_note({"causal_model": ""})
    assert "an LLM is asked for the causal model" in start_note({"causal_model": "llm:smollm2"})
