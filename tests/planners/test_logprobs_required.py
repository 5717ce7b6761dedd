"""``beta: logprobs``: a step whose answer has no usable token log-probabilities (none sent, or
strings) is a fault — retried, never cached or scored, then one error naming ``logprobs_fallback`` — unless
that option allows the fallback β = 0.7; a fallback step is stored as ``fallback`` (never ``logprobs``) and
counted in the report."""

from __future__ import annotations

import csv
import json
import sqlite3
import sys
from pathlib import Path

import pytest
import yaml

from causalplan import load_object, run_episode, troubleshooting_problem
from causalplan.errors import BackendError
from causalplan.llm import ScriptedBackend
from causalplan.planners.hybrid import HybridPlanner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "llm"))
from fake_server import fake_server

ANSWER = json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Lightbulb"]}})


def _problem():  # type: ignore[no-untyped-def]
    return troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")


def test_no_logprobs_is_a_fault_that_names_the_option() -> None:
    backend = ScriptedBackend([ANSWER] * 3)
    planner = HybridPlanner(llm=backend, beta="logprobs", retries=2, step_timeout_s=60)
    planner.backend.inner.base_delay_s = 0.0  # type: ignore[attr-defined]  # RetryingBackend: no wait in a test
    with pytest.raises(BackendError, match="gave up after 2 attempts") as err:
        run_episode(_problem(), planner, seed=0)
    assert "logprobs_fallback: true" in str(err.value) and "\n" not in str(err.value)
    assert len(backend.requests) == 2  # retried once, then stopped


def test_the_fallback_is_allowed_by_the_option_and_stored_as_fallback() -> None:
    planner = HybridPlanner(llm=ScriptedBackend([ANSWER] * 3), beta="logprobs", logprobs_fallback=True)
    result = run_episode(_problem(), planner, seed=0)
    assert result.steps[0].info.llm.beta_source == "fallback" and result.steps[0].info.llm.beta == 0.7
    assert planner.settings()["logprobs_fallback"] is True


@pytest.mark.parametrize("mode", ["ok", "logprob-strings"])  # "ok" sends no logprobs at all
def test_a_server_without_usable_logprobs_is_retried_never_cached(mode: str, tmp_path: Path) -> None:
    pytest.importorskip("openai")
    cache = tmp_path / "cache.sqlite"
    with fake_server(mode) as srv:
        planner = HybridPlanner(llm="openai:fake", base_url=srv.url, beta="logprobs", retries=2, cache=True,
                                cache_path=str(cache))
        planner.backend.inner.inner.base_delay_s = 0.0  # type: ignore[attr-defined]  # logging ∘ cache ∘ retries
        with pytest.raises(BackendError, match="logprobs_fallback"):
            run_episode(_problem(), planner, seed=0)
        assert srv.chat_calls == 2
        with sqlite3.connect(cache) as con:
            assert con.execute("SELECT count(*) FROM responses").fetchone()[0] == 0
        allowed = HybridPlanner(llm="openai:fake", base_url=srv.url, beta="logprobs", logprobs_fallback=True,
                                cache=False)
        steps = run_episode(_problem(), allowed, seed=0).steps
    assert {s.info.llm.beta_source for s in steps} == {"fallback"}


def test_the_report_counts_fallback_steps(tmp_path: Path) -> None:
    from causalplan.experiments import load_config, run_experiment
    from causalplan.report import build_report

    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps([ANSWER] * 10))
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({
        "name": "fb", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1, "beta": "logprobs",
        "planners": [{"name": "llm+hcm", "options": {"llm": f"scripted:{answers}", "logprobs_fallback": True}}],
    }))
    exp = load_config(config)
    run_experiment(exp, tmp_path / "s.sqlite", workers=1, progress=False)
    build_report(tmp_path / "s.sqlite", tmp_path / "out")
    with (tmp_path / "out" / "failures.csv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert sum(int(r["beta_fallback_steps"]) for r in rows) > 0
    assert "β was the fallback 0.7" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    strict = yaml.safe_load(config.read_text())
    del strict["planners"][0]["options"]["logprobs_fallback"]
    config.write_text(yaml.safe_dump(strict))
    assert load_config(config).config_hash != exp.config_hash  # the option changes results: it is hashed
