"""Configs are validated before any work starts, with messages naming the file and the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.errors import ConfigError
from causalplan.experiments import Store, list_presets, load_config, run_experiment


def test_presets_load_and_paper_is_the_full_grid() -> None:
    assert {"quick", "paper"} <= set(list_presets())
    paper = load_config("paper", skip_unavailable=True)
    cfg = paper.config
    assert len(cfg.objects) == 7 and len(cfg.tasks) == 2 and cfg.runs == 10 and cfg.faults == "all"
    assert [p.name for p in cfg.planners] == ["pomcp", "pomcp+hcm", "llm", "llm+hcm"]
    assert sum(len(v) for v in paper.faults.values()) == 3 + 7 + 6 + 8 + 15 + 7 + 12


def test_global_settings_reach_the_planners_that_take_them(small_config: Path) -> None:
    exp = load_config(small_config)
    greedy = next(p for p in exp.planners if p.label == "greedy+hcm")
    assert greedy.options == {"alpha": 0.9}
    assert next(p for p in exp.planners if p.label == "random").options == {}


def test_hash_follows_what_changes_episodes(tmp_path: Path) -> None:
    a = load_config(write_config(tmp_path / "a.yaml"))
    b = load_config(write_config(tmp_path / "b.yaml", description="same grid, other words"))
    c = load_config(write_config(tmp_path / "c.yaml", alpha=0.8))
    d = load_config(write_config(tmp_path / "d.yaml", seed=12))
    assert a.config_hash == b.config_hash
    assert len({a.config_hash, c.config_hash, d.config_hash}) == 3


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"objects": ["wall_lamp", "teapot"]}, "objects[1]: unknown object 'teapot'"),
        ({"tasks": ["assembly", "cooking"]}, "tasks.1"),
        ({"planners": [{"name": "greedy", "options": {"prior": "psychic"}}]}, "planners[0] (greedy).options"),
        ({"planners": [{"name": "greedy", "options": {"temperature": 1}}]},
         "planners[0] (greedy).options: planner greedy: unknown option temperature=1; its options: prior, alpha, tie_break"),
        ({"planners": [{"name": "greedy", "options": {"alpha": 2}}]},
         "planners[0] (greedy).options: planner greedy: option alpha=2: must be a number between 0 and 1"),
        ({"planners": [{"name": "llm+hcm", "options": {"llm": "scripted:missing.json"}}]},
         "planner llm+hcm (LLM backend scripted): option file='missing.json': no such file"),
        ({"beta": "high"}, "option beta='high': must be a number between 0 and 1 or 'logprobs'"),
        ({"planners": [{"name": "alphago"}]}, "planners[0] (alphago): unknown planner 'alphago'"),
        ({"planners": [{"name": "greedy"}, {"name": "greedy"}]}, "distinct `label`"),
        ({"faults": {"wall_lamp": ["Backplate"]}}, "faults.wall_lamp[0]: 'Backplate' is not a fault of wall_lamp"),
        ({"faults": {"sink": ["Taps"]}}, "faults.sink: not one of the experiment's objects"),
        ({"runs": 0}, "runs: Input should be greater than or equal to 1"),
        ({"alpha": 1.5}, "option alpha=1.5: must be a number between 0 and 1"),
        ({"causal_model": "crowd7"}, "causal_model: 'crowd7' for wall_lamp assembly: wall_lamp: no assembly causal model named"),
        ({"simulation": 10}, "simulation: Extra inputs are not permitted"),
        ({"comparisons": [["greedy+hcm", "nobody"]]}, "comparisons: 'nobody' is not a planner label"),
    ],
)
def test_bad_configs_name_the_file_and_field(tmp_path: Path, fields: dict, needle: str) -> None:
    path = write_config(tmp_path / "bad.yaml", **fields)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value)
    assert needle in str(info.value)


def test_corrupt_yaml_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "corrupt.yaml"
    path.write_text("name: x\nobjects: [wall_lamp\nplanners: {", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"corrupt\.yaml: line \d+: not valid YAML"):
        load_config(path)
    path.write_text("- just\n- a list\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="must be a YAML mapping"):
        load_config(path)


def test_unknown_preset(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown preset 'quik' \(did you mean 'quick'\?\); choose one of"):
        load_config("quik")


def test_mismatched_config_is_rejected_before_any_episode(tmp_path: Path) -> None:
    store = tmp_path / "r.sqlite"
    run_experiment(load_config(write_config(tmp_path / "a.yaml", runs=1)), store, workers=1, progress=False)
    before = Store(store).count()
    changed = load_config(write_config(tmp_path / "b.yaml", runs=1, seed=99))
    with pytest.raises(ConfigError, match="already holds experiment 't' with config hash") as info:
        run_experiment(changed, store, workers=1, progress=False)
    assert "b.yaml" in str(info.value)
    assert Store(store).count() == before


def test_cli_rejects_a_bad_config_with_one_line_and_no_store(tmp_path: Path) -> None:
    path = write_config(tmp_path / "bad.yaml", faults={"wall_lamp": ["Cord", "Cord"]})
    store = tmp_path / "never.sqlite"
    proc = subprocess.run(
        [sys.executable, "-m", "causalplan", "experiment", "run", str(path), "--store", str(store), "--no-progress"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert f"error: {path}: faults.wall_lamp[1]: fault 'Cord' is listed twice" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not store.exists()


def test_unavailable_planners_fail_or_are_skipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from causalplan.planners.options import NoOptions
    from causalplan.planners.registry import register_planner

    register_planner("ghost", "causalplan.planners.no_such_module:Ghost", options=NoOptions)
    path = write_config(tmp_path / "g.yaml", planners=[{"name": "greedy"}, {"name": "ghost"}])
    with pytest.raises(ConfigError, match=r"planners\[1\] \(ghost\): planner 'ghost' is not available"):
        load_config(path)
    exp = load_config(path, skip_unavailable=True)
    assert [p.label for p in exp.planners] == ["greedy"]


def test_cli_lists_presets() -> None:
    proc = subprocess.run([sys.executable, "-m", "causalplan", "experiment", "list-presets"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "\npaper\n" in "\n" + proc.stdout and "\nquick\n" in proc.stdout  # a name, then its description
