"""`llm: scripted:FILE` in a grid: answers per (episode, step), so results do not depend on the executor."""

from __future__ import annotations

import json
from pathlib import Path

from experiment_helpers import first_difference, snapshot, write_config

from causalplan.experiments import load_config, run_experiment


def _answer(action: str, *parts: str) -> str:
    return json.dumps({"reasoning": "r", "next_step": {"action": action, "parts": list(parts)}})


#: Ten answers (the wall lamp's step limit); which step gets which answer decides the reward.
ANSWERS = [
    _answer("Replace", "Cord"),
    "no idea",
    _answer("Replace", "Lightbulb"),
    _answer("Replace", "Socket"),
    _answer("Inspect_and_correct_if_necessary", "Lightbulb", "Cord"),
    _answer("Replace", "Cord"),
    _answer("Replace", "Lamp_body"),
    _answer("Replace", "Backplate"),
    _answer("Replace", "Lightbulb"),
    "still no idea",
]


def _config(tmp_path: Path, answers: list[str], name: str = "grid.yaml") -> Path:
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(answers), encoding="utf-8")
    llm = f"scripted:{script}"
    return write_config(
        tmp_path / name, objects=["wall_lamp"], tasks=["troubleshooting"], runs=4,
        planners=[{"name": "llm", "options": {"llm": llm}}, {"name": "llm+hcm", "options": {"llm": llm}}],
    )


def test_scripted_grid_does_not_depend_on_the_executor(tmp_path: Path) -> None:
    config = _config(tmp_path, ANSWERS)
    one = run_experiment(load_config(config), tmp_path / "one.sqlite", workers=1, progress=False)
    two = run_experiment(load_config(config), tmp_path / "two.sqlite", workers=2, progress=False)
    again = run_experiment(load_config(config), tmp_path / "again.sqlite", workers=2, progress=False)
    assert one.played == two.played == again.played == 3 * 4 * 2
    a, b, c = snapshot(tmp_path / "one.sqlite"), snapshot(tmp_path / "two.sqlite"), snapshot(tmp_path / "again.sqlite")
    assert [r["reward"] for r in a] == [r["reward"] for r in b], first_difference(a, b)
    assert a == b, first_difference(a, b)
    assert b == c, first_difference(b, c)
    # every llm episode of a fault got the script from its first answer: same steps whatever the run
    for fault in ("Lightbulb", "Cord"):
        runs = [r for r in a if r["planner"] == "llm" and r["fault"] == fault]
        assert len({json.dumps([s["action"] for s in r["trajectory"]]) for r in runs}) == 1
        assert runs[0]["trajectory"][0]["info"]["llm"]["raw"] == ANSWERS[0]


def test_the_config_hash_follows_the_script_content(tmp_path: Path) -> None:
    config = _config(tmp_path, ANSWERS)
    before = load_config(config).config_hash
    assert load_config(config).config_hash == before
    _config(tmp_path, [*ANSWERS[1:], ANSWERS[0]])  # same path, other content
    after = load_config(config).config_hash
    assert after != before
