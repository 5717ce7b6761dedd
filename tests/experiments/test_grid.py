"""The grid: every episode once, with seeds that depend only on the config seed and the key."""

from __future__ import annotations

from pathlib import Path

from experiment_helpers import write_config

from causalplan.experiments import episode_seed, expand, load_config


def test_grid_size_and_keys(tmp_path: Path) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", runs=3))
    specs = expand(exp)
    # (1 assembly + 3 wall-lamp faults + 6 flashlight faults) × 3 runs × 4 planners
    assert len(specs) == (2 + 3 + 6) * 3 * 4
    assert len({s.key for s in specs}) == len(specs)
    assert specs[0].key == "wall_lamp/assembly/-/0/greedy+hcm"
    assert {s.fault for s in specs if s.object == "wall_lamp" and s.task == "troubleshooting"} == {
        "Lightbulb", "Lightbulb-Cord", "Cord"
    }


def test_seeds_are_stable_and_shared_within_a_cell(tmp_path: Path) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml"))
    specs = expand(exp)
    again = expand(load_config(write_config(tmp_path / "d.yaml", planners=list(reversed(
        [{"name": "greedy", "label": "greedy+hcm"}, {"name": "random"}])))))
    seeds = {s.key: s.seed for s in specs}
    for s in again:
        assert seeds[s.key] == s.seed  # same key, same seed, whatever else is in the grid
    by_cell: dict[tuple, set[int]] = {}
    for s in specs:
        by_cell.setdefault(s.cell, set()).add(s.seed)
    assert all(len(v) == 1 for v in by_cell.values())
    assert len({next(iter(v)) for v in by_cell.values()}) == len(by_cell)


def test_seed_derivation_is_pinned(tmp_path: Path) -> None:
    """Literal values: a change to the derivation (hash, SeedSequence use, bit packing) or to the
    cell-key format would silently change every stored result, so it must fail here first."""
    assert episode_seed(11, "wall_lamp/assembly/-/0") == 4563813225086173937
    assert episode_seed(12, "wall_lamp/assembly/-/0") == 3889350671215758250
    assert episode_seed(0, "x") == 7425568379721408537
    specs = {s.key: s.seed for s in expand(load_config(write_config(tmp_path / "c.yaml")))}
    assert specs["wall_lamp/assembly/-/0/greedy+hcm"] == 4563813225086173937
    assert specs["wall_lamp/troubleshooting/Lightbulb-Cord/1/random"] == 1843720934488483251
    assert specs["flashlight/assembly/-/1/greedy+hcm"] == 2186625023103413731


def test_faults_subset_and_first_n(tmp_path: Path) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", faults=2))
    assert exp.faults == {"wall_lamp": ["Lightbulb", "Lightbulb-Cord"], "flashlight": exp.faults["flashlight"][:2]}
    exp = load_config(write_config(tmp_path / "d.yaml", faults={"wall_lamp": ["cord"]}))
    assert exp.faults["wall_lamp"] == ["Cord"] and len(exp.faults["flashlight"]) == 6
