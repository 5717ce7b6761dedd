"""A grid on a paid API: the budget stops it cleanly and a rerun resumes paying nothing twice; identical requests
of the llm and llm+hcm twins, of two processes and of a run killed and resumed are answered once; the spend is
stored and shown. Against the fault-injecting fake server (127.0.0.1): it counts every answer by its request body."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from experiment_helpers import first_difference, snapshot, stored_count
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import BUDGET_EXIT_STATUS
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.config import LLMOverride
from causalplan.llm.pricing import Price, PriceTable
from causalplan.run_options import BudgetOptions

LLM_TESTS = Path(__file__).resolve().parents[1] / "llm"
sys.path.insert(0, str(LLM_TESTS))

from fake_server import FakeServer  # noqa: E402

PRICES = PriceTable().with_prices({"fake-api": Price(2.5, 10.0, 1.25)})


def _answers() -> list[str]:
    from causalplan.objects import load_object
    from causalplan.pomdp import make_problems

    problem = make_problems(load_object("wall_lamp"), "troubleshooting")[0]
    return [json.dumps({"reasoning": "likely", "next_step": {"action": problem.action_for(a).verb,
                                                            "parts": list(a.parts)}}) for a in problem.attributes]


@pytest.fixture
def api():
    srv = FakeServer("ok", answers=_answers(), latency_s=(0.05, 0.15), lifetime_s=600, max_requests=10**6).start()
    yield srv
    srv.stop()


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump({"name": "api", "objects": ["wall_lamp"], "tasks": ["troubleshooting"],
                                    "planners": [{"name": "llm"}, {"name": "llm+hcm"}], "runs": 2, "seed": 5,
                                    "faults": 3}))
    return path


def _run(grid: Path, url: str, folder: Path, budget: BudgetOptions | None = None, store: str = "results.sqlite"):
    from causalplan.experiments import episode

    episode._PLANNERS.clear()  # this process plays the episodes (workers=1): its planners hold the previous cache
    os.environ["CAUSALPLAN_CACHE_DIR"] = str(folder / "cache")
    exp = load_config(grid, llm=LLMOverride("openai:fake-api", {"base_url": url}))
    return exp, run_experiment(exp, folder / store, progress=False, workers=1, prices=PRICES,
                               budget=budget or BudgetOptions(max_cost=None, max_tokens=None, max_calls=None))


def test_the_override_names_its_own_experiment(grid, api):
    exp = load_config(grid, llm=LLMOverride("openai:fake-api", {"base_url": api.url}))
    assert exp.name.startswith("api@fake-api~") and {p.options["llm"] for p in exp.planners} == {"openai:fake-api"}
    assert exp.config_hash != load_config(grid).config_hash
    assert load_config(grid, llm=LLMOverride("openai:gpt-4o")).name == "api@gpt-4o"


def test_a_call_budget_stops_the_grid_and_a_rerun_resumes_paying_nothing_twice(grid, api, tmp_path, monkeypatch):
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "unused"))  # restored after the test
    exp, first = _run(grid, api.url, tmp_path / "a", BudgetOptions(max_cost=None, max_tokens=None, max_calls=7))
    st = Store(tmp_path / "a" / "results.sqlite")
    assert first.budget_stop is not None and "of 7 calls sent" in first.budget_stop
    assert st.spend(exp.name).calls == 7 == sum(api.answered.values())  # exactly the budget: no overshoot
    assert 0 < stored_count(tmp_path / "a" / "results.sqlite") < first.total
    _, second = _run(grid, api.url, tmp_path / "a")
    assert second.budget_stop is None and stored_count(tmp_path / "a" / "results.sqlite") == second.total
    assert api.duplicates == 0  # the rerun asked nothing already answered
    assert st.spend(exp.name).calls == sum(api.answered.values()) == first.paid.calls + second.paid.calls
    assert max(st.spend_keys(exp.name).values()) == 1
    # the budget changed nothing of what was played: the same grid unstopped, on fresh caches, stores the same
    _, whole = _run(grid, api.url, tmp_path / "b")
    a, b = snapshot(tmp_path / "a" / "results.sqlite"), snapshot(tmp_path / "b" / "results.sqlite")
    assert a == b, first_difference(a, b)
    assert whole.paid.calls == first.paid.calls + second.paid.calls


def test_the_twins_of_a_cell_send_their_first_request_once(grid, api, tmp_path, monkeypatch):
    from io import StringIO

    from rich.console import Console

    from causalplan.experiments import episode

    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    episode._PLANNERS.clear()
    buf = StringIO()
    exp = load_config(grid, llm=LLMOverride("openai:fake-api", {"base_url": api.url}))
    summary = run_experiment(exp, tmp_path / "results.sqlite", workers=1, prices=PRICES, progress=True,
                             console=Console(file=buf, force_terminal=False, width=200))
    last = buf.getvalue().strip().splitlines()[-1]  # the plain progress line: the spend so far, the cache apart
    assert f"LLM paid {summary.paid.tokens:,} tokens, $" in last and f"cache {summary.cached_tokens:,}" in last
    cells = 3 * 2  # faults × runs: llm and llm+hcm ask the same first question of each
    assert summary.cached_calls >= cells and api.duplicates == 0
    st = Store(tmp_path / "results.sqlite")
    assert st.spend(exp.name).calls == sum(api.answered.values()) == summary.paid.calls
    plan = st.latest_plan(exp.name)  # what the run started from, for the report's planned-and-paid table
    assert plan is not None and plan["episodes_total"] == 12 and plan["requests_sent"] == 0
    assert summary.paid.cost_usd == pytest.approx(st.spend(exp.name).cost_usd) and summary.paid.cost_usd > 0
    rows = st.records(exp.name)
    calls = [c for r in rows for s in r.steps for c in [s.info.llm]]  # type: ignore[union-attr]
    assert all(c.server_model == "fake-api" for c in calls)
    assert sum(not c.cache_hit for c in calls) + summary.cached_calls == len(calls)
    assert all((c.cost_usd or 0) > 0 for c in calls if not c.cache_hit) and all(c.cost_usd == 0 for c in calls if c.cache_hit)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "causalplan", *args]


def test_the_command_line_budget_stop_is_exit_status_3_and_a_rerun_finishes(grid, api, tmp_path):
    env = {**os.environ, "CAUSALPLAN_CACHE_DIR": str(tmp_path / "cache")}
    store = str(tmp_path / "r.sqlite")
    cmd = _cli("experiment", "run", str(grid), "--llm", "openai:fake-api", "--base-url", api.url, "--store", store,
               "--no-progress", "--price", "fake-api=2.5,10", "--workers", "1")
    stopped = subprocess.run([*cmd, "--max-cost", "0.006"], capture_output=True, text=True, env=env, timeout=300)
    assert stopped.returncode == BUDGET_EXIT_STATUS, stopped.stderr
    last = stopped.stderr.strip().splitlines()[-1]
    assert last.startswith("stopped: budget reached: $") and "of $0.0060 spent" in last and "left: rerun" in last
    assert "Traceback" not in stopped.stderr and "LLM: paid" in stopped.stdout
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert api.duplicates == 0
    status = subprocess.run(_cli("status", store), capture_output=True, text=True, env=env, timeout=120)
    assert "LLM: paid" in status.stdout and "projected $" in status.stdout


@pytest.mark.parametrize("flags, fragment", [
    (["--max-cost", "-1"], "--max-cost -1: must be ≥ 0"),
    (["--max-calls", "-3"], "--max-calls -3: must be ≥ 0"),
    (["--max-cost", "abc"], "Invalid value for '--max-cost'"),
    (["--max-cost", "1"], "no price for fake-api (give --price fake-api=IN,OUT"),
    (["--max-cost", "1", "--price", "fake-api=1"], "give MODEL=IN,OUT"),
    (["--price", "fake-api=1,x"], "'x' is not a number"),
    (["-o", "temperature=0"], "need --llm SPEC"),
])
def test_bad_budget_and_price_flags_are_one_line_before_any_request(grid, api, tmp_path, flags, fragment):
    from cli_helpers import one_error

    base = ["experiment", "run", str(grid), "--store", str(tmp_path / "s.sqlite"), "--no-progress"]
    llm = [] if "-o" in flags else ["--llm", "openai:fake-api", "--base-url", api.url]
    result = CliRunner().invoke(app, [*base, *llm, *flags])
    one_error(result, fragment)
    assert api.chat_calls == 0


def test_a_run_killed_mid_way_resumes_without_asking_an_answered_request_again(grid, tmp_path):
    """kill -9 while requests are in flight, then the same command: the server answers no request twice, except
    those in flight at the kill (their answers died with the process)."""
    srv = FakeServer("ok", answers=_answers(), latency_s=(0.3, 0.6), lifetime_s=600, max_requests=10**6).start()
    try:
        env = {**os.environ, "CAUSALPLAN_CACHE_DIR": str(tmp_path / "cache")}
        store = str(tmp_path / "k.sqlite")
        cmd = _cli("experiment", "run", str(grid), "--llm", "openai:fake-api", "--base-url", srv.url, "--store", store,
                   "--no-progress", "--workers", "1")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                start_new_session=True)
        deadline = time.monotonic() + 120
        while sum(srv.answered.values()) < 8 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        in_flight = srv.in_flight
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
        answered_before = sum(srv.answered.values())
        assert answered_before >= 8
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        assert stored_count(store) == 12
        assert srv.duplicates <= in_flight + 1  # +1: one answered just as the kill came (counted, never received)
    finally:
        srv.stop()


def test_two_processes_on_one_store_and_cache_answer_nothing_twice(grid, api, tmp_path):
    env = {**os.environ, "CAUSALPLAN_CACHE_DIR": str(tmp_path / "cache")}
    store = str(tmp_path / "two.sqlite")
    cmd = _cli("experiment", "run", str(grid), "--llm", "openai:fake-api", "--base-url", api.url, "--store", store,
               "--no-progress", "--workers", "1")
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-800:] for o in outs]
    assert stored_count(store) == 12 and api.duplicates == 0


def test_run_stops_at_its_budget_with_exit_status_3(tmp_path):
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(_answers()[:1] * 10))  # the same wrong answer: the episode needs every step
    result = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb",
                                      "--planner", "llm", "--llm", f"scripted:{answers}", "--max-calls", "2"])
    assert result.exit_code == BUDGET_EXIT_STATUS, result.output
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("stopped: budget reached: 2 of 2 calls sent") and "Traceback" not in result.output
    assert not any(line.startswith("LLM: paid") for line in lines)  # scripted answers have no tokens to speak of
    ok = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb",
                                  "--planner", "greedy", "--max-cost", "1"])
    assert ok.exit_code == 0 and "LLM: paid" not in ok.stderr  # no LLM: nothing to say, nothing refused
