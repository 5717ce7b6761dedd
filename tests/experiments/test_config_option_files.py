"""Files named in planner options are found beside the config, and the config hash follows
their content — not the working directory, the checkout's location, or files that merely share
an option value's name (reviewer defects 9 and 10)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from experiment_helpers import write_config
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.digest import file_digest
from causalplan.experiments import Store, load_config
from causalplan.experiments.config import option_file_digests

#: The wall lamp's step limit of answers.
ANSWERS = [json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": [part]}})
           for part in ("Cord", "Lightbulb", "Socket", "Lamp_body", "Backplate") * 2]


def _scripted_config(folder: Path, **options: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "answers.json").write_text(json.dumps(ANSWERS), encoding="utf-8")
    return write_config(folder / "c.yaml", objects=["wall_lamp"], tasks=["troubleshooting"], faults=1, runs=1,
                        planners=[{"name": "llm", "options": {"llm": "scripted:answers.json", **options}}])


def test_an_answers_file_beside_the_config_is_found_from_another_working_directory(tmp_path, monkeypatch):
    config = _scripted_config(tmp_path / "rel")
    monkeypatch.chdir(tmp_path)
    exp = load_config("rel/c.yaml")
    answers = (tmp_path / "rel" / "answers.json").resolve()
    assert exp.planners[0].options["llm"] == f"scripted:{answers}"  # stored resolved
    assert exp.option_files == {"llm": {"llm": file_digest(answers)[:16]}}
    result = CliRunner().invoke(app, ["experiment", "run", "rel/c.yaml", "--store", "s.sqlite", "--workers", "1"])
    assert result.exit_code == 0, result.output
    assert Store(tmp_path / "s.sqlite").count(load_config(config).name) == 1


def test_the_hash_follows_the_files_content_not_its_path_or_the_working_directory(tmp_path, monkeypatch):
    config = _scripted_config(tmp_path / "a" / "rel")
    monkeypatch.chdir(tmp_path / "a")
    first = load_config("rel/c.yaml").config_hash
    moved = tmp_path / "elsewhere" / "checkout"  # the same folder in another checkout
    shutil.copytree(tmp_path / "a" / "rel", moved)
    monkeypatch.chdir(tmp_path)
    assert load_config(moved / "c.yaml").config_hash == load_config(config).config_hash == first
    # an absolute path written in the config hashes as its content too (two checkouts, two paths)
    written = []
    for folder in ("abs1", "abs2"):
        path = _scripted_config(tmp_path / folder)
        path.write_text(path.read_text().replace("scripted:answers.json", f"scripted:{path.parent / 'answers.json'}"))
        written.append(load_config(path))
    assert written[0].planners[0].options != written[1].planners[0].options
    assert written[0].config_hash == written[1].config_hash == first
    (moved / "answers.json").write_text(json.dumps(ANSWERS * 2), encoding="utf-8")
    assert load_config(moved / "c.yaml").config_hash != first  # new content, new hash


def test_only_declared_file_options_are_digested(tmp_path, monkeypatch):
    (tmp_path / "cfg").mkdir()
    config = write_config(tmp_path / "cfg" / "c.yaml", objects=["wall_lamp"], tasks=["assembly"], runs=1,
                          planners=[{"name": "llm", "options": {"llm": "smollm2", "cache_path": "cache.sqlite"}}])
    monkeypatch.chdir(tmp_path)
    before = load_config(config).config_hash
    assert load_config(config).planners[0].options["cache_path"] == str((tmp_path / "cfg" / "cache.sqlite").resolve())
    (tmp_path / "smollm2").write_text("not a model")  # a file named like the spec, in the working directory
    (tmp_path / "cfg" / "cache.sqlite").write_bytes(b"a cache that fills while the grid runs")
    after = load_config(config)
    assert after.option_files == {} and after.config_hash == before
    assert option_file_digests({"llm": "smollm2", "note": str(tmp_path / "smollm2")}) == {}


def test_a_gguf_model_beside_the_config_is_found(tmp_path, monkeypatch):
    pytest.importorskip("llama_cpp")
    folder = tmp_path / "rel"
    folder.mkdir()
    (folder / "m.gguf").write_bytes(b"GGUF" + bytes(1000))
    write_config(folder / "c.yaml", objects=["wall_lamp"], tasks=["assembly"], runs=1,
                 planners=[{"name": "llm", "label": "a", "options": {"llm": "m.gguf"}},
                           {"name": "llm", "label": "b", "options": {"llm": "gguf:m.gguf"}}])
    monkeypatch.chdir(tmp_path)
    exp = load_config("rel/c.yaml")
    model = (folder / "m.gguf").resolve()
    assert [p.options["llm"] for p in exp.planners] == [str(model), f"gguf:{model}"]
    assert exp.option_files == {"a": {"llm": file_digest(model)[:16]}, "b": {"llm": file_digest(model)[:16]}}
