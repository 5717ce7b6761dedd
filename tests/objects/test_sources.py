"""Causal-model specs: every value resolves to the right models with stable ids, or fails with a clear error."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import CausalplanError, ConfigError, ObjectFileError
from causalplan.objects import (
    CausalModel,
    Task,
    basu2025_files,
    load_object,
    parse_causal_model_spec,
    read_causal_model,
    read_causal_models,
    resolve_causal_model,
    resolve_causal_models,
    write_causal_models,
)
from causalplan.objects.basu2025 import DATA_DIR_ENV, data_dir, parse_manifest
from causalplan.objects.sources import sample_participants

A, T = Task.ASSEMBLY, Task.TROUBLESHOOTING
WALL_CROWD = "assembly/Wall (Final)_planner_embeddings.txt"


@pytest.fixture
def wall():
    return load_object("wall_lamp")


# ----- expert, none, attached names ------------------------------------------------------------
def test_expert_none_and_attached_names_need_no_data(wall, monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "missing"))  # the catalogue's models never read the folder
    (expert,) = resolve_causal_models(wall, A, "expert")
    assert expert is wall.causal_model(A, "expert") and expert.name == "expert"
    (none,) = resolve_causal_models(wall, T, "none")
    assert none.name == "none" and none.attributes == frozenset() and none.task is T
    sink = load_object("sink")
    (sink_2,) = resolve_causal_models(sink, A, "sink_2")
    assert sink_2.name == "sink_2" and sink_2.attributes != sink.causal_model(A).attributes


def test_unknown_spec_names_the_forms_and_the_attached_models(wall) -> None:
    expected = r"wall_lamp: no assembly causal model named 'novice'; use one of .*crowd#K.*attached to wall_lamp: expert"
    with pytest.raises(ConfigError, match=expected):
        resolve_causal_models(wall, A, "novice")
    with pytest.raises(ConfigError, match=r"'models/none\.txt': no such file"):
        resolve_causal_models(wall, A, "models/none.txt")
    with pytest.raises(ConfigError, match="empty causal model"):
        parse_causal_model_spec("  ")


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("crowd:0", r"N of crowd:N must be a whole number ≥ 1, got '0'"),
        ("crowd:ten", r"N of crowd:N must be a whole number ≥ 1, got 'ten'"),
        ("crowd#0", r"K of crowd#K must be a whole number ≥ 1"),
        ("crowd#-3", r"K of crowd#K must be a whole number ≥ 1, got '-3'"),
        ("llm:", r"name the LLM"),
    ],
)
def test_malformed_specs_are_rejected_before_any_file_is_read(spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_causal_model_spec(spec)


def test_spec_parsing_without_an_object() -> None:
    upper = parse_causal_model_spec("CROWD:5")
    assert (upper.kind, upper.count) == ("crowd", 5)
    s = parse_causal_model_spec("crowd:5")
    assert (s.kind, s.count, s.line, s.single) == ("crowd", 5, None, False)
    s = parse_causal_model_spec("crowd#37")
    assert (s.kind, s.count, s.line, s.single) == ("crowd", None, 37, True)
    s = parse_causal_model_spec("llm:openai:gpt-4o")
    assert (s.kind, s.arg) == ("llm", "openai:gpt-4o")
    assert parse_causal_model_spec("sink_2").kind == "name"


# ----- the published kinds -----------------------------------------------------------------------
def test_crowd_counts_are_one_participant_per_line_and_the_manifest_counts_the_non_empty(basu2025_dir: Path) -> None:
    counts = {}
    for entry in basu2025_files(basu2025_dir):
        if entry.kind != "crowd":
            continue
        models = resolve_causal_models(load_object(entry.object), entry.task, "crowd", data_dir=basu2025_dir)
        counts[entry.object, str(entry.task)] = (len(models), sum(1 for m in models if m.attributes))
        assert [m.name for m in models] == [f"crowd#{k}" for k in range(1, len(models) + 1)]
        assert sum(1 for m in models if m.attributes) == entry.models
    assert counts == {
        ("wall_lamp", "assembly"): (100, 100),
        ("desk_lamp", "assembly"): (100, 100),
        ("flashlight", "assembly"): (100, 99),  # line 84 is blank: a participant with the empty model
        ("kerosene_lamp", "assembly"): (100, 100),
        ("sink", "assembly"): (42, 42),
        ("toilet", "assembly"): (41, 41),
        ("bicycle", "assembly"): (37, 37),
        ("wall_lamp", "troubleshooting"): (100, 100),
        ("desk_lamp", "troubleshooting"): (100, 100),
        ("flashlight", "troubleshooting"): (100, 100),
        ("kerosene_lamp", "troubleshooting"): (100, 100),
    }


def test_crowd_k_is_line_k_of_the_published_file(wall, basu2025_dir: Path) -> None:
    (m,) = resolve_causal_models(wall, A, "crowd#37", data_dir=basu2025_dir)
    line = (basu2025_dir / WALL_CROWD).read_text().splitlines()[36]
    assert m.name == "crowd#37" and m.source.endswith(":37")
    assert m.attributes == read_causal_model(basu2025_dir / WALL_CROWD, wall, A, 37).attributes
    assert {a.label for a in m.attributes} == {
        "-".join(sorted((wall.resolve_part(x) for x in e.split(",")), key=wall.parts.index)) for e in line.split("|")
    }
    flash = load_object("flashlight")
    (blank,) = resolve_causal_models(flash, A, "crowd#84", data_dir=basu2025_dir)
    assert blank.name == "crowd#84" and blank.attributes == frozenset() and "blank line" in blank.source
    with pytest.raises(ConfigError, match=r"no line 101; the file has 100 lines"):
        resolve_causal_models(wall, A, "crowd#101", data_dir=basu2025_dir)


def test_crowd_n_is_reproducible_from_the_seed(wall, basu2025_dir: Path) -> None:
    first = resolve_causal_models(wall, A, "crowd:10", data_dir=basu2025_dir, seed=7)
    again = resolve_causal_models(wall, A, "crowd:10", data_dir=basu2025_dir, seed=7)
    other = resolve_causal_models(wall, A, "crowd:10", data_dir=basu2025_dir, seed=8)
    assert [m.name for m in first] == [m.name for m in again] and first == again
    assert len(first) == 10 and len({m.name for m in first}) == 10
    assert [m.name for m in first] != [m.name for m in other]
    every = {m.name: m for m in resolve_causal_models(wall, A, "crowd", data_dir=basu2025_dir)}
    assert all(every[m.name] == m for m in first)  # the sampled models are the participants' own
    # nested: the sample of 10 holds the sample of 5 for the same seed
    assert set(sample_participants(100, 5, 7)) <= set(sample_participants(100, 10, 7))
    assert sample_participants(100, 10, 7) == [int(m.name[6:]) for m in first]
    with pytest.raises(ConfigError, match="there are 100 participants; draw 1 to 100"):
        resolve_causal_models(wall, A, "crowd:101", data_dir=basu2025_dir, seed=0)
    with pytest.raises(ConfigError, match="draws participants from a seed"):
        resolve_causal_models(wall, A, "crowd:3", data_dir=basu2025_dir)


def test_sampling_is_pinned() -> None:
    """The draw is a documented function of the seed (SHA-256 ranks), not of a library's generator."""
    assert sample_participants(10, 3, 0) == sorted(
        sorted(range(1, 11), key=lambda k: __import__("hashlib").sha256(f"0:{k}".encode()).digest())[:3]
    )


@pytest.mark.parametrize(
    ("obj", "task", "kind"),
    [
        ("wall_lamp", T, "aggregate"),
        ("desk_lamp", T, "ensemble"),
        ("flashlight", A, "chatgpt"),
        ("kerosene_lamp", T, "chatgpt"),
    ],
)
def test_other_published_kinds(basu2025_dir: Path, obj: str, task: Task, kind: str) -> None:
    o = load_object(obj)
    (m,) = resolve_causal_models(o, task, kind, data_dir=basu2025_dir)
    entry = next(e for e in basu2025_files(basu2025_dir) if (e.object, e.task, e.kind) == (obj, task, kind))
    (from_file,) = read_causal_models(basu2025_dir / entry.path, o, task)
    assert m.name == kind and m.attributes == from_file.attributes and m.attributes


@pytest.mark.parametrize(
    ("obj", "task", "kind", "exists"),
    [
        ("wall_lamp", A, "aggregate", r"published for it: expert, crowd, chatgpt"),
        ("sink", T, "crowd", r"published for it: none"),
        ("bicycle", A, "chatgpt", r"published for it: expert, crowd;"),
    ],
)
def test_a_kind_not_published_for_the_object_names_the_kinds_that_are(
    basu2025_dir: Path, obj: str, task: Task, kind: str, exists: str
) -> None:
    with pytest.raises(ConfigError, match=rf"no {kind} causal model is published for {obj} {task}; the kinds {exists}"):
        resolve_causal_models(load_object(obj), task, kind, data_dir=basu2025_dir)


# ----- the data folder -------------------------------------------------------------------------
def test_a_missing_data_folder_says_where_the_files_come_from(wall, monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(ConfigError) as err:
        resolve_causal_models(wall, A, "crowd")
    text = str(err.value)
    assert "Basu et al. (2025)" in text and DATA_DIR_ENV in text and "github.com/Semanti1" in text
    assert str(tmp_path / "nowhere") in text and "\n" not in text
    with pytest.raises(ConfigError, match="holds no basu2025 manifest"):
        resolve_causal_models(wall, A, "aggregate", data_dir=tmp_path)


def test_the_data_folder_comes_from_the_argument_the_env_or_beside_the_checkout(
    basu2025_dir: Path, monkeypatch, tmp_path: Path
) -> None:
    monkeypatch.delenv(DATA_DIR_ENV, raising=False)
    monkeypatch.setenv("CAUSALPLAN_DATA_DIR", str(basu2025_dir.parent))  # beside the checkout, or fetched there
    assert data_dir().resolve() == basu2025_dir.resolve()
    copy = tmp_path / "data"
    (copy / "assembly").mkdir(parents=True)
    (copy / "README.md").write_text(
        "| file | object | task | kind | models |\n|---|---|---|---|---|\n"
        "| assembly/mine.txt | wall_lamp | assembly | crowd | 2 |\n"
    )
    (copy / "assembly" / "mine.txt").write_text("cord,lightbulb\n\nbackplate,lampbody\n")
    monkeypatch.setenv(DATA_DIR_ENV, str(copy))
    models = resolve_causal_models(load_object("wall_lamp"), A, "crowd")
    assert [m.name for m in models] == ["crowd#1", "crowd#2", "crowd#3"] and len(models[1]) == 0
    assert data_dir(basu2025_dir) == basu2025_dir  # the argument wins over the variable


def test_manifest_braces_expand_in_order_and_repeat() -> None:
    text = (
        "| file | object | task | kind | models |\n|---|---|---|---|---|\n"
        "| t/T {Wall,Desk,Flash,Kero}_x.txt | the four lamps | troubleshooting | crowd | 100 each |\n"
        "| t/T {…} Agg_x.txt | the four lamps | troubleshooting | aggregate of participants | 1 each |\n"
        "| a/sink 2.txt | sink | assembly | expert (variant 2) | 1 |\n"
    )
    rows = parse_manifest(text)
    assert [(r.path, r.object, r.kind, r.models) for r in rows[:5]] == [
        ("t/T Wall_x.txt", "wall_lamp", "crowd", 100),
        ("t/T Desk_x.txt", "desk_lamp", "crowd", 100),
        ("t/T Flash_x.txt", "flashlight", "crowd", 100),
        ("t/T Kero_x.txt", "kerosene_lamp", "crowd", 100),
        ("t/T Wall Agg_x.txt", "wall_lamp", "aggregate", 1),
    ]
    assert (rows[-1].kind, rows[-1].variant) == ("expert", "2")
    with pytest.raises(ConfigError, match=r"README.md:3: cannot read the manifest row: 2 files for 1 objects"):
        parse_manifest("| file | object | task | kind | models |\n|-|-|-|-|-|\n| {a,b}.txt | sink | assembly | crowd | 1 |\n")


# ----- files ------------------------------------------------------------------------------------
def test_file_and_file_line(wall, tmp_path: Path) -> None:
    path = tmp_path / "mine.txt"
    path.write_text("cord,lightbulb|backplate,lampbody\n\nlampbody,lightbulb\n")
    models = resolve_causal_models(wall, A, str(path))
    assert [m.name for m in models] == ["file:mine.txt:1", "file:mine.txt:2", "file:mine.txt:3"]
    assert [len(m) for m in models] == [2, 0, 1]
    (line3,) = resolve_causal_models(wall, A, f"{path}:3")
    assert line3 == models[2]
    (blank,) = resolve_causal_models(wall, A, f"{path}:2")
    assert blank.attributes == frozenset() and blank.name == "file:mine.txt:2"
    with pytest.raises(ConfigError, match=r"mine.txt: no line 4; the file has 3 lines"):
        resolve_causal_models(wall, A, f"{path}:4")
    with pytest.raises(ConfigError, match=r"LINE of FILE:LINE must be a whole number ≥ 1, got '0'"):
        resolve_causal_models(wall, A, f"{path}:0")


def test_a_bad_line_is_reported_and_by_the_switch_skipped_or_rejected(wall, tmp_path: Path, caplog) -> None:
    path = tmp_path / "models.txt"
    path.write_text("cord,lightbulb\ncord,socket\nbackplate,lampbody\n")
    with pytest.raises(ObjectFileError, match=r"models.txt:2: edge 1 'cord,socket': 'socket' is not a part of wall_lamp"):
        resolve_causal_models(wall, A, str(path))
    with caplog.at_level(logging.WARNING, logger="causalplan.objects"):
        models = resolve_causal_models(wall, A, str(path), on_bad_model="skip")
    assert [m.name for m in models] == ["file:models.txt:1", "file:models.txt:3"]  # never silently changed
    assert "models.txt:2" in caplog.text and "skipped" in caplog.text
    (good,) = resolve_causal_models(wall, A, f"{path}:3")  # the bad line 2 does not stop line 3
    assert {a.label for a in good.attributes} == {"Backplate-Lamp_body"}
    with pytest.raises(ObjectFileError, match=r"models.txt:2"):
        resolve_causal_models(wall, A, f"{path}:2")
    with pytest.raises(ConfigError, match="unknown on_bad_model 'ignore'"):
        resolve_causal_models(wall, A, str(path), on_bad_model="ignore")


def test_one_model_or_a_clear_refusal(wall, basu2025_dir: Path) -> None:
    assert resolve_causal_model(wall, A, "crowd:1", data_dir=basu2025_dir, seed=3).name.startswith("crowd#")
    with pytest.raises(ConfigError, match=r"'crowd' names 100 models \(crowd#1 … crowd#100\); name one"):
        resolve_causal_model(wall, A, "crowd", data_dir=basu2025_dir)


def test_crowd_file_round_trip(basu2025_dir: Path, tmp_path: Path) -> None:
    flash = load_object("flashlight")
    models = resolve_causal_models(flash, A, "crowd", data_dir=basu2025_dir)
    path = write_causal_models(tmp_path / "flash.txt", models, flash)
    back = read_causal_models(path, flash, A)
    assert [m.attributes for m in back] == [m.attributes for m in models]
    assert path.read_text().splitlines()[83] == ""  # the empty participant stays a blank line
    troubleshooting = resolve_causal_models(flash, T, "aggregate", data_dir=basu2025_dir)
    path = write_causal_models(tmp_path / "agg.txt", troubleshooting, flash)
    assert [m.attributes for m in read_causal_models(path, flash, T)] == [m.attributes for m in troubleshooting]
    assert "Batteries,Batteries" in path.read_text()  # a part is written a,a


def test_digest_names_the_attribute_set(wall, basu2025_dir: Path) -> None:
    expert = wall.causal_model(A)
    same = CausalModel.from_attributes("other", A, expert.attributes)
    assert expert.digest() == same.digest() and len(expert.digest()) == 12
    crowd = resolve_causal_models(wall, A, "crowd", data_dir=basu2025_dir)
    assert len({m.digest() for m in crowd}) == len({m.attributes for m in crowd}) > 1
    assert CausalModel.from_attributes("none", A, ()).digest() != expert.digest()


# ----- the run command ----------------------------------------------------------------------------
def test_run_plays_a_participant_and_refuses_many(basu2025_dir: Path, monkeypatch) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(basu2025_dir))
    runner = CliRunner()
    base = ["run", "--object", "wall_lamp", "--task", "assembly", "--planner", "greedy"]
    ok = runner.invoke(app, [*base, "--causal-model", "crowd#37"])
    assert ok.exit_code == 0, ok.output
    assert "solved" in ok.output
    bad = runner.invoke(app, [*base, "--causal-model", "crowd"])
    assert bad.exit_code == 2
    assert "names 100 models" in bad.output or "names 100 models" in str(bad.stderr_bytes or b"", "utf-8")


def test_errors_are_causalplan_errors(wall) -> None:
    with pytest.raises(CausalplanError):
        resolve_causal_models(wall, A, "crowd#x")


def test_an_unreadable_file_is_one_line_naming_it(wall, tmp_path: Path) -> None:
    path = tmp_path / "latin1.txt"
    path.write_bytes(b"cord,lightbulb\nc\xf6rd,lightbulb\n")
    with pytest.raises(ObjectFileError, match=r"latin1.txt: not UTF-8 text"):
        resolve_causal_models(wall, A, f"{path}:1")


def test_an_llm_model_is_made_by_the_elicitor_the_caller_passes(wall) -> None:
    """objects never imports llm: ``llm:SPEC`` is elicited by what the caller hands in (the LLM layer's
    ``elicited_model``), and without it the spec is one line saying so."""
    with pytest.raises(ConfigError, match=r"^causal model 'llm:smollm2': an llm: model is elicited by an LLM"):
        resolve_causal_models(wall, A, "llm:smollm2", seed=3)
    asked = []

    def elicit(obj, task, spec, seed):
        asked.append((obj.name, task, spec, seed))
        return CausalModel(f"llm:{spec}", task, frozenset({wall.attribute("Cord", "Lightbulb")}), "test")

    (m,) = resolve_causal_models(wall, A, "llm: smollm2", seed=3, elicit=elicit)
    assert asked == [("wall_lamp", A, "smollm2", 3)] and m.name == "llm:smollm2"
    assert resolve_causal_model(wall, A, "llm:x", elicit=elicit).name == "llm:x" and asked[-1][3] == 0  # no seed: 0
