"""`experiment run` names the grid as the config does (or as --name / --llm say)."""

from __future__ import annotations

from pathlib import Path

import yaml
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.experiments import Store


def test_a_run_stores_its_episodes_under_the_configs_name(tmp_path: Path) -> None:
    # the run once stored the grid as "lease_stale_s": a loop over the store flags reused the variable of --name
    config = tmp_path / "grid.yaml"
    config.write_text(yaml.safe_dump({"name": "g", "objects": ["wall_lamp"], "tasks": ["assembly"],
                                      "planners": [{"name": "random"}], "runs": 1}), encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(config), "--store", str(tmp_path / "r.sqlite"),
                                      "--no-progress"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("g (")
    assert [e.id for e in Store(tmp_path / "r.sqlite").experiments()] == ["g"]
