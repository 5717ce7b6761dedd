"""``causalplan experiment plan``: the figures of a small grid worked out by hand — worst-case calls, the closed-form
and measured expectations, prompt tokens counted with OpenAI's tokenizer, the requests the response cache answers
(after a run against a fake OpenAI-compatible server filled it; the plan itself sends nothing), the cost
arithmetic, ``--json`` — and the bad input (one line, exit status 2)."""

from __future__ import annotations

import json
import sqlite3
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.config import LLMOverride
from causalplan.experiments.plan import ASSUMED_ANSWER_TOKENS, plan_experiment
from causalplan.llm.backends.base import DEFAULT_MAX_TOKENS, DEFAULT_REASONING_MAX_TOKENS
from causalplan.llm.pricing import PriceTable, price_table
from causalplan.llm.prompts import HistoryEntry, build_messages
from causalplan.objects import load_object
from causalplan.pomdp import make_problems
from cli_helpers import one_error

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "llm"))
from fake_server import DEFAULT_ANSWER, fake_server

runner = CliRunner()


@pytest.fixture(autouse=True)
def _no_key_and_own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No API key anywhere (a plan needs none), and the default response cache in this test's folder."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache-dir"))


def _config(tmp_path: Path, planners: list[dict[str, Any]], *, faults: Any = "all", runs: int = 1,
            tasks: tuple[str, ...] = ("troubleshooting",)) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump({"name": "g", "objects": ["wall_lamp"], "tasks": list(tasks), "planners": planners,
                                    "runs": runs, "seed": 5, "faults": faults}), encoding="utf-8")
    return path


def _planner(plan: Any, label: str) -> Any:
    return next(p for p in plan.planners if p.planner == label)


def _o200k_prompt_tokens(messages: Any) -> int:
    """OpenAI's count of a chat prompt, done here apart: o200k_base tokens of each message, 3 a message, 3 for the reply."""
    import bpe_openai

    enc = bpe_openai.get_encoding("o200k_base")
    return sum(len(enc.encode(m.content)) + 3 for m in messages) + 3


# ----- figures without a store or a cache --------------------------------------------------------
def test_worst_and_expected_calls_of_a_hand_checkable_grid(tmp_path: Path) -> None:
    # wall lamp troubleshooting: A = 10 actions, 3 faults, every fault in the expert HCM (3 attributes)
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}},
                                {"name": "llm+hcm", "options": {"llm": "openai:gpt-4o"}}, {"name": "random"}], runs=2)
    plan = plan_experiment(load_config(config))
    assert (plan.episodes_total, plan.episodes_llm, plan.episodes_stored) == (18, 12, 0)
    llm, hybrid = _planner(plan, "llm"), _planner(plan, "llm+hcm")
    for p in (llm, hybrid):
        assert p.figures.episodes == 6
        assert p.figures.calls_worst == 6 * 10  # the step limit, one sample a step
        assert p.figures.calls_cached == 0
        assert p.answer_limit_tokens == DEFAULT_MAX_TOKENS and not p.reasoning_model
        assert p.figures.completion_tokens_paid_worst == 60 * DEFAULT_MAX_TOKENS
    # random play: the one fault uniform over 10 positions, 5.5 steps; greedy on the HCM: uniform over the 3 first, 2
    assert llm.figures.calls_expected == pytest.approx(6 * 5.5)
    assert hybrid.figures.calls_expected == pytest.approx(6 * 2.0)
    assert "random play" in llm.calls_how and "greedy on the HCM" in hybrid.calls_how
    assert llm.figures.completion_tokens_paid_expected == pytest.approx(6 * 5.5 * ASSUMED_ANSWER_TOKENS["full"])
    assert plan.total.calls_worst == 120 and plan.total.calls_paid_expected == pytest.approx(45)


def test_prompt_tokens_are_the_real_prompts_counted_with_the_models_tokenizer(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}], faults={"wall_lamp": ["Cord"]})
    plan = plan_experiment(load_config(config))
    p = _planner(plan, "llm")
    assert p.tokens_exact and p.tokens_how == "o200k_base (bpe-openai)"
    obj = load_object("wall_lamp")
    (problem,) = make_problems(obj, "troubleshooting", ["Cord"])
    history = [HistoryEntry(str(a), False) for a in problem.actions]
    counts = [_o200k_prompt_tokens(build_messages(obj, "troubleshooting", history[:s])) for s in range(10)]
    assert counts[0] == 622  # the first prompt of the wall lamp's troubleshooting, as OpenAI counts it
    assert p.figures.prompt_tokens_paid_worst == sum(counts)
    # random play reaches step s with probability (11 - s) / 10
    assert p.figures.prompt_tokens_paid_expected == pytest.approx(sum(c * (10 - i) / 10 for i, c in enumerate(counts)))


def test_a_model_without_a_tokenizer_is_an_estimate_said_so(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:deepseek-chat"}}])
    p = _planner(plan_experiment(load_config(config)), "llm")
    assert not p.tokens_exact and p.tokens_how.startswith("estimate")
    text = plan_experiment(load_config(config)).text()
    assert "counted by estimate: 4 characters a token" in text


def test_cost_arithmetic_at_a_given_price(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}])
    plan = plan_experiment(load_config(config), prices=price_table(["gpt-4o=2,8"]))
    p = _planner(plan, "llm")
    f = p.figures
    assert p.price_source == "given" and p.price is not None and p.price.cached_input is None
    assert p.cost.worst == pytest.approx((f.prompt_tokens_paid_worst * 2 + f.completion_tokens_paid_worst * 8) / 1e6)
    assert p.cost.expected == pytest.approx((round(f.prompt_tokens_paid_expected) * 2
                                             + round(f.completion_tokens_paid_expected) * 8) / 1e6)
    assert plan.cost.expected == pytest.approx(p.cost.expected) and plan.cost.worst == pytest.approx(p.cost.worst)
    shipped = _planner(plan_experiment(load_config(config)), "llm")
    assert shipped.price_source == "list price on 2025-08-01" and shipped.price == PriceTable().lookup("gpt-4o")
    assert shipped.cost.worst == pytest.approx((f.prompt_tokens_paid_worst * 2.5 + f.completion_tokens_paid_worst * 10) / 1e6)


def test_a_reasoning_model_has_its_allowance_and_an_assumed_reasoning_figure(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:o3-mini", "reasoning_effort": "high"}}],
                     faults={"wall_lamp": ["Cord"]})
    plan = plan_experiment(load_config(config))
    p = _planner(plan, "llm")
    assert p.reasoning_model and p.reasoning_effort == "high"
    assert p.answer_limit_tokens == DEFAULT_REASONING_MAX_TOKENS
    assert p.figures.reasoning_tokens_paid_worst == 10 * DEFAULT_REASONING_MAX_TOKENS
    assert p.figures.reasoning_tokens_paid_expected == pytest.approx(5.5 * 4_000)
    assert p.figures.completion_tokens_paid_expected == pytest.approx(5.5 * (ASSUMED_ANSWER_TOKENS["full"] + 4_000))
    assert "assumed" in p.reasoning_how and "effort high" in p.reasoning_how
    out = plan.to_json()["planners"][0]
    assert out["reasoning_allowance_tokens_per_call"] == 25_000 and out["reasoning_model"] is True


def test_an_unknown_model_gets_tokens_and_the_no_price_line(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:mystery-1"}}])
    plan = plan_experiment(load_config(config))
    p = _planner(plan, "llm")
    assert p.cost.expected is None and p.figures.prompt_tokens_paid_worst > 0
    text = plan.text()
    assert "no price for mystery-1 (give --price mystery-1=IN,OUT" in text
    assert plan.to_json()["total"]["unpriced_models"] == ["mystery-1"]


# ----- the response cache, filled by a run against a fake server ---------------------------------
def _fake_grid(tmp_path: Path, url: str) -> Path:
    # the fake server always answers Replace(Lightbulb): against the fault Cord, the llm episode repeats it to the
    # step limit (10 requests, each prompt with a longer history)
    return _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o", "base_url": url,
                                                          "cache_path": str(tmp_path / "cache.sqlite")}}],
                   faults={"wall_lamp": ["Cord"]}, runs=2)


def test_the_cache_answers_what_a_run_asked_and_the_plan_sends_nothing(tmp_path: Path) -> None:
    with fake_server("ok") as srv:
        config = _fake_grid(tmp_path, srv.url)
        exp = load_config(config)
        run_experiment(exp, tmp_path / "a.sqlite", workers=1, progress=False, limit=1)
        sent = srv.chat_calls
        st = Store(tmp_path / "a.sqlite")
        (record,) = st.records("g")
        assert sent == record.n_steps == 10
        plan = plan_experiment(load_config(config), tmp_path / "fresh.sqlite")  # nothing stored there: both to play
        assert srv.chat_calls == sent  # the plan sent nothing
        p = _planner(plan, "llm")
        assert p.figures.episodes == 2 and p.figures.episodes_cached == 1
        assert p.figures.calls_cached == 10
        assert p.figures.prompt_tokens_cached == 10 * 42  # as the (fake) server reported them
        # the other episode (another seed: other requests) misses at once: random play, 5.5 calls, 10 at most
        assert p.figures.calls_paid_expected == pytest.approx(5.5) and p.figures.calls_paid_worst == 10
        assert not (tmp_path / "fresh.sqlite").exists()  # planning made no store

        # one answer of the played episode gone from the cache: the replay answers 2 steps, then misses at the 3rd
        db = sqlite3.connect(tmp_path / "cache.sqlite")
        keys = [k for k, r in db.execute("SELECT key, request FROM responses") if json.loads(r)["step"] == 2]
        assert len(keys) == 1
        db.execute("DELETE FROM responses WHERE key = ?", keys)
        db.commit()
        db.close()
        p = _planner(plan_experiment(load_config(config), tmp_path / "fresh.sqlite"), "llm")
        assert srv.chat_calls == sent
        assert p.figures.episodes_cached == 0 and p.figures.calls_cached == 2
        # given it passed step 2, the fault is uniform over steps 3..10: E = Σ_{s=3..10} (11 - s) / 8 = 4.5 more calls
        assert p.figures.calls_paid_expected == pytest.approx(4.5 + 5.5)
        assert p.figures.calls_paid_worst == 8 + 10


def test_stored_episodes_are_skipped_and_measure_the_rest(tmp_path: Path) -> None:
    with fake_server("ok") as srv:
        config = _fake_grid(tmp_path, srv.url)
        run_experiment(load_config(config), tmp_path / "a.sqlite", workers=1, progress=False, limit=1)
        plan = plan_experiment(load_config(config), tmp_path / "a.sqlite")
    assert (plan.episodes_total, plan.episodes_stored, plan.episodes_llm_stored) == (2, 1, 1)
    p = _planner(plan, "llm")
    assert p.figures.episodes == 1
    # measured: the stored episode took the whole 10 steps, so the other one is expected to
    assert "measured from 1 stored episode" in p.calls_how
    assert p.figures.calls_paid_expected == pytest.approx(10)
    words = len(DEFAULT_ANSWER.split())  # the fake server's completion count
    assert p.completion_how.startswith(f"measured: {words} a call over 10 stored calls")
    assert p.figures.completion_tokens_paid_expected == pytest.approx(10 * words)


# ----- the command line --------------------------------------------------------------------------
def test_json_prints_the_same_figures_named_by_what_they_count(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}])
    result = runner.invoke(app, ["experiment", "plan", str(config), "--json", "--store", str(tmp_path / "s.sqlite")])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    plan = plan_experiment(load_config(config))
    assert out["requests_sent"] == 0
    assert out["episodes_total"] == 3 and out["episodes_with_llm_to_play"] == 3
    (p,) = out["planners"]
    for name in ("calls_worst", "calls_expected", "calls_cached", "calls_paid_expected", "prompt_tokens_paid_expected",
                 "prompt_tokens_paid_worst", "completion_tokens_paid_expected", "reasoning_tokens_paid_expected",
                 "cost_usd_expected", "cost_usd_worst", "answer_limit_tokens_per_call"):
        assert isinstance(p[name], int | float), name
    assert p["calls_worst"] == 30 and p["calls_expected"] == round(16.5)
    assert p["prompt_tokens_paid_worst"] == _planner(plan, "llm").figures.prompt_tokens_paid_worst
    assert out["total"]["cost_usd_worst"] == round(plan.cost.worst, 4)
    assert out["models"][0]["model"] == "gpt-4o" and out["prices_date"] == "2025-08-01"


def test_the_llm_override_plans_the_grid_as_the_run_would_name_it(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm"}, {"name": "random"}])
    result = runner.invoke(app, ["experiment", "plan", str(config), "--llm", "openai:gpt-4o", "-o", "temperature=0.7",
                                 "--store", str(tmp_path / "s.sqlite")])
    assert result.exit_code == 0, result.output
    exp = load_config(config, llm=LLMOverride("openai:gpt-4o", {"temperature": 0.7}))
    assert result.stdout.startswith(f"plan of {exp.name} (config {exp.config_hash}); nothing was sent")
    assert "llm (openai gpt-4o)" in result.stdout


@pytest.mark.parametrize(("price", "fragment"), [
    ("gpt-4o=abc,1", "'abc' is not a number"),
    ("gpt-4o=-1,2", "must be a number ≥ 0"),
    ("gpt-4o=2", "give MODEL=IN,OUT"),
])
def test_a_bad_price_is_one_line(tmp_path: Path, price: str, fragment: str) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}])
    one_error(runner.invoke(app, ["experiment", "plan", str(config), "--price", price]), "--price", fragment)


def test_a_bad_prices_file_and_options_without_llm_are_one_line(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}])
    bad = tmp_path / "prices.yaml"
    bad.write_text("gpt-4o: {input: lots, output: 2}\n", encoding="utf-8")
    one_error(runner.invoke(app, ["experiment", "plan", str(config), "--prices", str(bad)]), "gpt-4o", "not a number")
    one_error(runner.invoke(app, ["experiment", "plan", str(config), "-o", "temperature=1"]), "need --llm")
    one_error(runner.invoke(app, ["experiment", "plan", str(config), "--llm", "nonsense:x"]), "unknown LLM spec")



def test_samples_multiply_the_calls_and_share_the_prompt(tmp_path: Path) -> None:
    one = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}], faults={"wall_lamp": ["Cord"]})
    p1 = _planner(plan_experiment(load_config(one)), "llm")
    three = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o", "samples": 3, "selection": "vote"}}],
                    faults={"wall_lamp": ["Cord"]})
    p3 = _planner(plan_experiment(load_config(three)), "llm")
    assert p3.samples == 3
    assert p3.figures.calls_worst == 3 * 10 and p3.figures.calls_expected == pytest.approx(3 * 5.5)
    assert p3.figures.prompt_tokens_paid_worst == p1.figures.prompt_tokens_paid_worst  # one n = 3 request a step
    assert p3.figures.completion_tokens_paid_worst == 3 * p1.figures.completion_tokens_paid_worst


def test_a_folder_is_not_a_store(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "llm", "options": {"llm": "openai:gpt-4o"}}])
    one_error(runner.invoke(app, ["experiment", "plan", str(config), "--store", str(tmp_path)]), "not a results store")


def test_planning_elicits_nothing_and_leaves_the_experiment_as_it_was(tmp_path: Path) -> None:
    (tmp_path / "m.json").write_text(json.dumps(["Cord"]), encoding="utf-8")
    path = tmp_path / "axis.yaml"
    path.write_text(yaml.safe_dump({
        "name": "axis", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1,
        "causal_model": ["expert", f"llm:scripted:{tmp_path / 'm.json'}"],
        "planners": [{"name": "llm+hcm", "options": {"llm": "openai:gpt-4o"}},
                     {"name": "llm+hcm", "label": "evolving", "options": {"llm": "openai:gpt-4o", "evolve": True}}],
    }), encoding="utf-8")
    exp = load_config(path)
    plan = plan_experiment(exp)
    assert all(isinstance(m, str) for m in exp.causal_models[("wall_lamp", "troubleshooting")][1:])  # not elicited
    assert any("is not elicited yet" in n for n in plan.notes)
    assert _planner(plan, "llm+hcm").figures.episodes == 2 * 3  # both models of the axis, every fault
    assert "not replayed" in _planner(plan, "evolving").cache_how
