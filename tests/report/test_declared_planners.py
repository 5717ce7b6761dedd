"""The report tells LLM planners and their +hcm partner by the planners' declarations
(``PlannerInfo.llm`` / ``.baseline``), not by their names or settings; a store whose planner
is no longer registered (a plugin gone) still reports (reviewer defect 12)."""

from __future__ import annotations

import json
import sqlite3

import pytest
import yaml
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import UnknownPlannerError
from causalplan.experiments import load_config, run_experiment
from causalplan.planners.options import HybridOptions
from causalplan.planners.registry import planner_info, register_planner
from causalplan.report import build_report
from causalplan.report.tables import is_llm_hcm_row, is_llm_row

ANSWERS = [json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": [part]}})
           for part in ("Cord", "Lightbulb", "Nonexistent_part", "Socket", "Lamp_body") * 2]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    folder = tmp_path_factory.mktemp("declared")
    (folder / "answers.json").write_text(json.dumps(ANSWERS), encoding="utf-8")
    config = {"name": "decl", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1, "seed": 1, "faults": 1,
              "planners": [{"name": "llm", "options": {"llm": "scripted:answers.json"}}, {"name": "greedy"}]}
    (folder / "c.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    path = folder / "s.sqlite"
    run_experiment(load_config(folder / "c.yaml"), path, workers=1, progress=False)
    return path


def _edit(src, dst, planner, change):
    with sqlite3.connect(src) as a, sqlite3.connect(dst) as b:
        a.backup(b)  # the store may hold its tables in the WAL
    con = sqlite3.connect(dst)
    with con:
        rows = con.execute("SELECT episode_key, planner_settings FROM episodes WHERE planner = ?", (planner,)).fetchall()
        for key, settings in rows:
            name, new = change(json.loads(settings))
            con.execute("UPDATE episodes SET planner = ?, planner_settings = ? WHERE episode_key = ?",
                        (name, json.dumps(new), key))
    con.close()
    return dst


def test_the_declaration_not_the_settings_makes_an_llm_planner(store, tmp_path):
    # the llm planner's settings name its backend under another key: it is still an LLM planner (declared)
    def rename(settings):
        return "llm", {("model" if k == "llm" else k): v for k, v in settings.items()}

    edited = _edit(store, tmp_path / "e.sqlite", "llm", rename)
    result = build_report(edited, tmp_path / "out")
    assert {r["planner"] for r in result.failures} == {"llm"}
    out = CliRunner().invoke(app, ["failures", str(edited)])
    assert out.exit_code == 0 and "wall_lamp" in out.output, out.output


def test_a_store_with_a_planner_no_longer_registered_still_reports(store, tmp_path):
    gone = _edit(store, tmp_path / "g.sqlite", "llm", lambda s: ("gone-plugin", s))
    with pytest.raises(UnknownPlannerError):
        planner_info("gone-plugin")
    result = build_report(gone, tmp_path / "out")
    assert len(result.failures) == 1 and result.failures[0]["answers"] > 0  # its stored settings name an LLM
    out = CliRunner().invoke(app, ["failures", str(gone)])
    assert out.exit_code == 0 and "wall_lamp" in out.output, out.output


def test_the_llm_hcm_partner_is_the_declared_one():
    register_planner("my-hybrid", planner_info("llm+hcm").factory, options=HybridOptions, llm=True, uses_hcm=True,
                     baseline="llm")
    assert is_llm_hcm_row({"planner": "my-hybrid", "planner_settings": {}})
    assert is_llm_hcm_row({"planner": "llm+hcm"}) and not is_llm_hcm_row({"planner": "llm"})
    assert not is_llm_row({"planner": "greedy", "planner_settings": {"llm": "smollm2"}})
    unregistered = {"planner": "gone", "planner_settings": {"llm": "smollm2"}}
    assert is_llm_row(unregistered) and not is_llm_hcm_row(unregistered)
    assert is_llm_hcm_row({**unregistered, "axes": {"beta": 0.5}})
