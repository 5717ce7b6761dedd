"""Grid axes: causal models, α and β sweeps, evolving models — parsing, validation, pairing, chains."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from experiment_helpers import write_config

from causalplan.errors import ConfigError
from causalplan.experiments import Store, expand, list_presets, load_config, run_experiment
from causalplan.experiments.axes import axes_of, sweep_values
from causalplan.objects import Task, load_object, resolve_causal_model
from causalplan.objects.basu2025 import data_dir
from causalplan.planners import expected_task_reward, make_planner
from causalplan.planners.evolve import EvidenceCounts, EvolvedModel, play_chain, posterior_means
from causalplan.planners.record import Step
from causalplan.pomdp import make_problems
from causalplan.pomdp.reward import StepKind

try:
    data_dir()
    HAVE_DATA = True
except ConfigError:
    HAVE_DATA = False
needs_data = pytest.mark.skipif(not HAVE_DATA, reason="Basu et al.'s files (../shared/basu2025) are not here")

GREEDY = [{"name": "greedy"}, {"name": "random"}]


def _load(tmp_path: Path, **fields: object):
    return load_config(write_config(tmp_path / "c.yaml", **{"planners": GREEDY, **fields}))


# ----- presets and unchanged hashes -----------------------------------------------------------
def test_single_values_keep_the_presets_hashes_and_keys() -> None:
    assert load_config("quick").config_hash == "317ad67d5929a795"
    assert load_config("paper").config_hash == "fd4b953833cdacc3"
    keys = [s.key for s in expand(load_config("quick"))]
    assert keys[0] == "wall_lamp/assembly/-/0/pomcp" and "wall_lamp/troubleshooting/Lightbulb/0/llm+hcm" in keys


@needs_data
def test_the_crowd_and_sensitivity_presets_load() -> None:
    assert {"crowd", "sensitivity"} <= set(list_presets())
    crowd = load_config("crowd")
    assert [p.name for p in crowd.planners] == ["pomcp+hcm", "greedy", "llm+hcm"]
    names = [m.name for m in crowd.models_for("wall_lamp", "troubleshooting")]
    assert names[0] == "expert" and sum(n.startswith("crowd#") for n in names) == 100
    assert {"aggregate", "ensemble", "chatgpt"} <= set(names)
    assert "aggregate" not in [m.name for m in crowd.models_for("wall_lamp", "assembly")]
    sens = load_config("sensitivity")
    assert sens.sweeps["alpha"] == [0.5, 0.6, 0.7, 0.8, 0.9, 0.99]
    assert sens.sweeps["beta"] == [0.1, 0.3, 0.5, 0.7, 0.9, "logprobs"]
    labels = [p.label for p in sens.planners]
    assert len([x for x in labels if x.startswith("llm+hcm ")]) == 36 and "llm+hcm α=0.99 β=logprobs" in labels
    assert "llm" in labels and "greedy α=0.5" in labels and len([x for x in labels if x.startswith("greedy")]) == 6


# ----- α and β --------------------------------------------------------------------------------
def test_sweep_values() -> None:
    assert sweep_values("alpha", 0.9) == [0.9]
    assert sweep_values("alpha", {"start": 0.5, "stop": 0.9, "step": 0.1}) == [0.5, 0.6, 0.7, 0.8, 0.9]
    assert sweep_values("alpha", {"start": 0.1, "stop": 0.3, "step": 0.1}) == [0.1, 0.2, 0.3]  # no 0.30000000000000004
    assert sweep_values("beta", [0.1, "logprobs"]) == [0.1, "logprobs"]


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"alpha": [0.5, 1.5]}, "alpha[1]: option alpha=1.5: must be a number between 0 and 1"),
        ({"alpha": []}, "alpha: the list is empty"),
        ({"alpha": [0.5, 0.5]}, "alpha[1]: 0.5 is listed twice"),
        ({"alpha": {"start": 0.5, "stop": 0.9}}, "alpha: a range is {start, stop, step} (missing step)"),
        ({"alpha": {"start": 0.5, "stop": 0.9, "step": 0}}, "alpha.step: must be greater than 0"),
        ({"alpha": {"start": 0.9, "stop": 0.5, "step": 0.1}}, "alpha: stop 0.5 is below start 0.9"),
        ({"alpha": {"start": "a", "stop": 0.9, "step": 0.1}}, "alpha.start: must be a number"),
        ({"beta": [0.7, "high"]}, "beta[1]: option beta='high': must be a number between 0 and 1 or 'logprobs'"),
    ],
)
def test_bad_sweeps_name_the_field(tmp_path: Path, fields: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, **fields)
    assert str(tmp_path / "c.yaml") in str(info.value) and needle in str(info.value)


def test_sweeps_multiply_only_the_hcm_planners_that_declare_them(tmp_path: Path) -> None:
    exp = _load(tmp_path, alpha=[0.6, 0.9], beta=[0.5, 0.7],
                planners=[{"name": "greedy"}, {"name": "greedy", "label": "fixed", "options": {"alpha": 0.8}},
                          {"name": "random"}])
    assert [p.label for p in exp.planners] == ["greedy α=0.6", "greedy α=0.9", "fixed", "random"]
    assert [p.options.get("alpha") for p in exp.planners] == [0.6, 0.9, 0.8, None]
    specs = expand(exp)
    assert "wall_lamp/assembly/-/0/greedy α=0.6" in {s.key for s in specs}
    assert {s.axes["alpha"] for s in specs if s.planner_label.startswith("greedy")} == {0.6, 0.9}


# ----- the causal model -----------------------------------------------------------------------
@needs_data
@pytest.mark.parametrize(
    ("value", "needle"),
    [
        ("crowd7", "causal_model: 'crowd7' for wall_lamp assembly: wall_lamp: no assembly causal model named 'crowd7'"),
        (["expert", "crowd#500"], "causal_model[1]: 'crowd#500' for wall_lamp assembly:"),
        (["expert", "crowd:0"], "causal_model[1]: 'crowd:0' for wall_lamp assembly: causal model 'crowd:0': N of crowd:N"),
        ("no_such_file.txt", "causal_model: 'no_such_file.txt' for wall_lamp assembly: causal model 'no_such_file.txt': no such"),
        ("aggregate", "causal_model: 'aggregate' for wall_lamp assembly: no aggregate causal model is published for wall_lamp"),
        (["expert", "expert"], "causal_model[1]: 'expert' is listed twice"),
        (["crowd", "crowd#3"], "causal_model[1]: 'crowd#3' names crowd#3 for wall_lamp assembly, which an earlier entry names"),
        ({"assembly": "expert"}, "causal_model: no entry for the task troubleshooting"),
        ({"assembly": "expert", "cooking": "none"}, "causal_model.cooking: not a task"),
        ([3], "causal_model[0]: must be a causal-model spec"),
        ("llm:", "causal_model: 'llm:' for wall_lamp assembly: causal model 'llm:': name the LLM"),
    ],
)
def test_bad_causal_models_name_the_field(tmp_path: Path, value: object, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, causal_model=value)
    assert str(tmp_path / "c.yaml") in str(info.value)
    assert needle in str(info.value)


@needs_data
def test_line_out_of_range_and_files_relative_to_the_config(tmp_path: Path) -> None:
    (tmp_path / "models.txt").write_text("Lightbulb,Cord\nLightbulb,Lamp_body|Cord,Lamp_body\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"causal_model: 'models.txt:9' for wall_lamp assembly: .*models.txt.*9"):
        _load(tmp_path, causal_model="models.txt:9", tasks=["assembly"], objects=["wall_lamp"])
    exp = _load(tmp_path, causal_model=["expert", "models.txt:2"], tasks=["assembly"], objects=["wall_lamp"])
    assert [m.name for m in exp.models_for("wall_lamp", "assembly")] == ["expert", "file:models.txt:2"]
    exp = _load(tmp_path, causal_model="models.txt", tasks=["assembly"], objects=["wall_lamp"])
    assert [m.name for m in exp.models_for("wall_lamp", "assembly")] == ["file:models.txt:1", "file:models.txt:2"]
    with pytest.raises(ConfigError, match="which an earlier entry names too"):
        _load(tmp_path, causal_model=["models.txt", "models.txt:2"], tasks=["assembly"], objects=["wall_lamp"])


def test_missing_data_folder_says_where_the_files_come_from(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write_config(tmp_path / "c.yaml", planners=GREEDY, causal_model="crowd"), data_dir=tmp_path / "nowhere")
    assert "causal_model: 'crowd' for wall_lamp assembly:" in str(info.value)
    assert "Semanti1" in str(info.value)


@needs_data
def test_crowd_n_draws_from_the_grid_seed_and_is_recorded(tmp_path: Path) -> None:
    a = _load(tmp_path, causal_model="crowd:5", seed=11)
    b = _load(tmp_path, causal_model="crowd:5", seed=11)
    c = _load(tmp_path, causal_model="crowd:5", seed=12)
    names = lambda e: [m.name for m in e.models_for("wall_lamp", "assembly")]  # noqa: E731
    assert names(a) == names(b) != names(c) and len(names(a)) == 5
    assert a.config_hash == b.config_hash != c.config_hash
    recorded = a.to_json()["causal_models"]["wall_lamp/assembly"]
    assert [r.split("@")[0] for r in recorded] == names(a)
    assert all(len(r.split("@")[1]) == 12 for r in recorded)


@needs_data
def test_axis_values_are_paired_on_the_same_seeds(tmp_path: Path) -> None:
    exp = _load(tmp_path, causal_model=["expert", "none", "crowd:2"], alpha=[0.7, 0.9], runs=2)
    specs = expand(exp)
    seeds: dict[tuple, set[int]] = {}
    for s in specs:
        seeds.setdefault(s.cell, set()).add(s.seed)
    assert all(len(v) == 1 for v in seeds.values())  # every model, α and planner of a cell: one seed
    greedy = [s for s in specs if s.planner == "greedy" and s.cell == ("wall_lamp", "assembly", None, 0)]
    assert len(greedy) == 4 * 2  # 4 models × 2 α values
    assert {s.key for s in greedy} >= {"wall_lamp/assembly/-/0/none/greedy α=0.7", "wall_lamp/assembly/-/0/expert/greedy α=0.9"}
    random_ = [s for s in specs if s.planner == "random" and s.cell == ("wall_lamp", "assembly", None, 0)]
    assert [s.key for s in random_] == ["wall_lamp/assembly/-/0/random"]  # no HCM: played once
    # the seeds are those of the one-model grid: adding axis values does not move them
    plain = {s.cell: s.seed for s in expand(_load(tmp_path, runs=2))}
    assert all(plain[s.cell] == s.seed for s in specs)


@needs_data
def test_the_store_row_carries_the_model_id_digest_and_axes(tmp_path: Path) -> None:
    exp = _load(tmp_path, causal_model=["expert", "crowd#37"], objects=["wall_lamp"], tasks=["assembly"], runs=1)
    store = tmp_path / "r.sqlite"
    run_experiment(exp, store, workers=1, progress=False)
    rows = {r["episode_key"]: r for r in Store(store).episodes("t")}
    row = rows["wall_lamp/assembly/-/0/crowd#37/greedy"]
    crowd = next(m for m in exp.models_for("wall_lamp", "assembly") if m.name == "crowd#37")
    assert row["causal_model"]["name"] == "crowd#37" and row["causal_model"]["digest"] == crowd.digest()
    assert axes_of(row)["causal_model"] == "crowd#37" and axes_of(row)["planner"] == "greedy"
    assert rows["wall_lamp/assembly/-/0/random"]["axes"]["planner"] == "random"


# ----- evolving models ------------------------------------------------------------------------
WALL = load_object("wall_lamp")
T = Task.TROUBLESHOOTING


def _step(attr: str, kind: StepKind, ok: bool) -> Step:
    return Step(step=1, action=f"Replace({attr})", attribute=attr, kind=kind, observation=ok, reward=0, basu_reward=0)


def test_evidence_counts_on_a_hand_made_sequence() -> None:
    counts = EvidenceCounts()
    counts.add_episode([_step("Cord", StepKind.NEW, False), _step("Lightbulb", StepKind.NEW, True)])
    counts.add_episode([_step("Cord", StepKind.REPEAT, False), _step("Lightbulb", StepKind.NEW, False),
                        {"attribute": "Cord", "kind": "new", "observation": True}, _step("Backplate", StepKind.INVALID, False)])
    assert counts.evidence() == (("Cord", 1, 1), ("Lightbulb", 1, 1)) and counts.episodes == 2
    none = resolve_causal_model(WALL, T, "none")
    (problem,) = make_problems(WALL, T, ["Cord"], counts.model(none))
    assert isinstance(problem.causal_model, EvolvedModel) and problem.causal_model.digest() == none.digest()
    means = {a.label: p for a, p in posterior_means(problem.attributes, problem.hcm_attributes(), 0.9, 2.0,
                                                     problem.causal_model.evidence).items()}
    assert means["Cord"] == pytest.approx((2 * 0.1 + 1) / (2 + 2))  # (w(1 − α) + s) / (w + s + f)
    assert means["Backplate"] == pytest.approx(0.1)  # untried (the invalid step taught nothing)
    # an evolving greedy planner starts from those means; a fixed one ignores the evidence
    policy = make_planner("greedy", evolve=True).start(problem, np.random.default_rng(0))
    assert {a.label: p for a, p in policy.belief.items()} == pytest.approx(means)
    fixed = make_planner("greedy").start(problem, np.random.default_rng(0))
    assert all(p == pytest.approx(0.1) for _, p in fixed.belief.items())


def test_evolving_hcm_of_the_hybrid_and_the_pomcp_prior() -> None:
    from causalplan.planners.evolve import evolved_hcm
    from causalplan.planners.pomcp.planner import prior_probabilities

    counts = EvidenceCounts()
    for _ in range(3):
        counts.add_episode([_step("Cord", StepKind.NEW, True)])
    (problem,) = make_problems(WALL, T, ["Cord"], counts.model(resolve_causal_model(WALL, T, "none")))
    assert {a.label for a in evolved_hcm(problem, 0.9, 2.0)} == {"Cord"}  # (0.2 + 3) / 5 ≥ 1/2
    p = prior_probabilities(problem, "hcm", 0.9, 2.0)
    assert p[problem.attribute_index[WALL.parse_attribute("Cord")]] == pytest.approx(3.2 / 5)


def test_evolving_greedy_rises_from_none_to_the_expert_level_over_20_episodes() -> None:
    """Wall-lamp troubleshooting from the empty model: the fault locations in a random order, 21 episodes."""
    none = resolve_causal_model(WALL, T, "none")
    faults = make_problems(WALL, T, None, none)
    evolving, fixed = [], []
    for chain in range(20):
        rng = np.random.default_rng(1000 + chain)
        problems = [faults[i] for i in rng.permutation(np.tile(np.arange(len(faults)), 7))]
        seeds = [int(x) for x in rng.integers(2**31, size=len(problems))]
        evolving.append([r.reward_pct for r in play_chain(problems, make_planner("greedy", evolve=True), seeds)])
        fixed.append([r.reward_pct for r in play_chain(problems, make_planner("greedy"), seeds)])
    ev, fx = np.array(evolving), np.array(fixed)
    expert = expected_task_reward(WALL, "troubleshooting").reward_pct  # 90 %
    assert ev[:, 0].mean() < expert - 25  # the first episode knows nothing
    assert ev[:, -8:].mean() >= expert - 4  # the last episodes play at the expert's level
    assert fx[:, -8:].mean() < expert - 25  # without evolving nothing is learnt
    assert ev[:, -8:].mean() > ev[:, :3].mean() + 15


def test_an_evolving_grid_plays_each_chain_in_order_and_resumes(tmp_path: Path) -> None:
    path = write_config(tmp_path / "e.yaml", objects=["wall_lamp"], tasks=["troubleshooting"], runs=4,
                        causal_model="none", planners=[{"name": "greedy", "label": "evolving", "options": {"evolve": True}},
                                                       {"name": "greedy", "label": "fixed"}])
    exp = load_config(path)
    specs = [s for s in expand(exp) if s.chain]
    assert len({s.chain for s in specs}) == 1 and sorted(s.chain_index for s in specs) == list(range(12))
    store = tmp_path / "e.sqlite"
    run_experiment(exp, store, workers=2, progress=False, limit=7)
    run_experiment(load_config(path), store, workers=2, progress=False)
    rows = sorted((r for r in Store(store).episodes("t") if r["axes"]["evolve"]), key=lambda r: r["axes"]["episode_index"])
    assert [r["axes"]["evolved_from"] for r in rows] == list(range(12))  # episode k learnt from the k before it
    # the same chain played in one go gives the same episodes (the evidence was rebuilt from the store)
    once = tmp_path / "once.sqlite"
    run_experiment(load_config(path), once, workers=1, progress=False)
    again = {r["episode_key"]: r["trajectory"] for r in Store(once).episodes("t")}
    assert all(again[r["episode_key"]] == r["trajectory"] for r in rows)
    fixed_axes = [r["axes"] for r in Store(store).episodes("t") if not r["axes"]["evolve"]]
    assert sorted(a["episode_index"] for a in fixed_axes) == list(range(12))


# ----- the command line -----------------------------------------------------------------------
def test_cli_causal_model_limit_and_data_dir(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from causalplan.cli import app

    runner = CliRunner()
    path = write_config(tmp_path / "c.yaml", planners=GREEDY, objects=["wall_lamp"], tasks=["assembly"], runs=1)
    store = str(tmp_path / "r.sqlite")
    out = runner.invoke(app, ["experiment", "run", str(path), "--store", store, "--no-progress", "--limit", "2",
                              "--causal-model", "expert", "--causal-model", "none"])
    assert out.exit_code == 0, out.output
    assert "2 episodes played, 0 already stored, 3 in the grid" in out.output
    assert {r["episode_key"] for r in Store(store).episodes("t")} <= {
        "wall_lamp/assembly/-/0/expert/greedy", "wall_lamp/assembly/-/0/none/greedy", "wall_lamp/assembly/-/0/random"}
    out = runner.invoke(app, ["experiment", "run", str(path), "--store", str(tmp_path / "s.sqlite"), "--no-progress",
                              "--causal-model", "crowd", "--data-dir", str(tmp_path / "nowhere")])
    assert out.exit_code == 2 and "causal_model: 'crowd' for wall_lamp assembly:" in out.output


def test_an_llm_made_model_is_an_axis_value(tmp_path: Path) -> None:
    import json

    script = tmp_path / "answers.json"
    script.write_text(json.dumps(['{"reasoning": "b", "connections": [["Backplate", "Lamp_body"], ["Lamp_body", "Lightbulb"]]}']))
    exp = _load(tmp_path, causal_model=["expert", f"llm:scripted:{script}"], objects=["wall_lamp"], tasks=["assembly"], runs=1)
    assert exp.causal_models[("wall_lamp", "assembly")][1] == f"llm:scripted:{script}"  # elicited when the grid expands
    before = exp.canonical()
    made = exp.models_for("wall_lamp", "assembly")[1]
    assert made.name == f"llm:scripted:{script}" and {a.label for a in made.attributes} == {"Backplate-Lamp_body",
                                                                                          "Lamp_body-Lightbulb"}
    keys = {s.key for s in expand(exp)}
    assert f"wall_lamp/assembly/-/0/llm:scripted:{script}/greedy" in keys
    assert exp.canonical() == before  # the hash does not depend on whether the model was elicited yet
    with pytest.raises(ConfigError, match=r"causal_model\[1\]: 'llm:nonsense:x' for wall_lamp assembly"):
        _load(tmp_path, causal_model=["expert", "llm:nonsense:x"], objects=["wall_lamp"], tasks=["assembly"])


@needs_data
def test_the_episode_limit_counts_every_axis_value(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"causal_model: the grid has 1,050,198 episodes; at most 1,000,000"):
        _load(tmp_path, causal_model="crowd", objects=["wall_lamp"], tasks=["troubleshooting"], runs=3466,
              planners=[{"name": "greedy"}, {"name": "random"}])  # 3 faults × 3,466 runs × (100 models + random once)
