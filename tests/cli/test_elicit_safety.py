"""`causalplan elicit` keeps what is stored and checks its numbers; the basu2025 data folder's files are one line.

- ``--out FILE`` refuses a file that exists (its ``<stem>.aggregate<suffix>`` and
  ``<stem>.elicit.json`` too) before the LLM is asked, unless ``--force``; the object file and
  the scripted answers it reads are refused even with ``--force``; files are written atomically.
- ``--temperature`` is checked by the LLM planners' declaration (as for ``run``); ``--seed`` like
  ``run``'s (an integer ≥ 0).
- A non-UTF-8, oversized or otherwise unreadable manifest ``README.md`` in
  ``$CAUSALPLAN_BASU2025_DIR``, and manifest rows naming files outside the folder, are one line.
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError
from cli_helpers import one_error

OBJECT_FILE = Path(__file__).resolve().parents[1] / "assist" / "my_lamp.yaml"
ANSWERS = [json.dumps({"reasoning": "x", "connections": [["Cord", "Lightbulb"]]})]


def _answers(tmp: Path) -> Path:
    path = tmp / "el.json"
    path.write_text(json.dumps(ANSWERS))
    return path


def _elicit(tmp: Path, *extra: str, obj: str = "wall_lamp") -> list[str]:
    return ["elicit", "--object", obj, "--task", "assembly", "--llm", f"scripted:{_answers(tmp)}", *extra]


def _store(path: Path) -> Path:
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id INTEGER PRIMARY KEY, data TEXT)")
    db.executemany("INSERT INTO episodes (data) VALUES (?)", [("x" * 1000,)] * 90)
    db.commit()
    db.close()
    return path


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ----- --out never overwrites what exists --------------------------------------------------------
@pytest.mark.parametrize(("which", "samples"), [("out", "1"), ("record", "1"), ("out", "3"), ("aggregate", "3"),
                                                ("record", "3")])
def test_an_existing_output_is_refused_and_kept(which: str, samples: str, tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / "victim.sqlite"
    existing = {"out": out, "aggregate": folder / "victim.aggregate.sqlite", "record": folder / "victim.elicit.json"}[which]
    _store(existing)
    before = _snapshot(folder)
    result = CliRunner().invoke(app, _elicit(tmp_path, "--samples", samples, "--out", str(out)))
    one_error(result, str(existing), "exists", "--force")
    assert _snapshot(folder) == before  # nothing written beside it either
    assert not result.stdout.strip()  # refused before the LLM was asked


def test_force_replaces_the_outputs_atomically(tmp_path: Path) -> None:
    out = _store(tmp_path / "victim.sqlite")
    out.chmod(0o600)
    record = tmp_path / "victim.elicit.json"
    record.write_text("old")
    result = CliRunner().invoke(app, _elicit(tmp_path, "--out", str(out), "--force"))
    assert result.exit_code == 0, result.stderr
    assert out.read_text() == "Lightbulb,Cord\n" and json.loads(record.read_text())["llm"].startswith("scripted:")
    assert out.stat().st_mode & 0o777 == 0o600  # the replaced file keeps its permissions
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_new_output_is_written(tmp_path: Path) -> None:
    out = tmp_path / "models" / "wall.txt"
    result = CliRunner().invoke(app, _elicit(tmp_path, "--out", str(out)))
    assert result.exit_code == 0, result.stderr
    assert out.read_text() == "Lightbulb,Cord\n" and (tmp_path / "models" / "wall.elicit.json").is_file()


@pytest.mark.parametrize("force", [[], ["--force"]], ids=["plain", "force"])
def test_the_object_file_is_never_an_output(force: list[str], tmp_path: Path) -> None:
    obj = tmp_path / "my_lamp.yaml"
    obj.write_bytes(OBJECT_FILE.read_bytes())
    before = obj.read_bytes()
    result = CliRunner().invoke(app, _elicit(tmp_path, "--out", str(obj), *force, obj=str(obj)))
    one_error(result, str(obj))
    assert obj.read_bytes() == before


@pytest.mark.parametrize("force", [[], ["--force"]], ids=["plain", "force"])
def test_the_scripted_answers_file_is_never_an_output(force: list[str], tmp_path: Path) -> None:
    answers = _answers(tmp_path)
    before = answers.read_bytes()
    result = CliRunner().invoke(app, _elicit(tmp_path, "--out", str(answers), *force))
    one_error(result, str(answers))
    assert answers.read_bytes() == before


def test_a_folder_as_out_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    one_error(CliRunner().invoke(app, _elicit(tmp_path, "--out", str(tmp_path / "d"), "--force")), "not a regular file")


def test_an_interrupted_write_leaves_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A crash between writing and renaming leaves the old file whole (and no temporary file)."""
    import causalplan.objects.basu2025 as basu
    from causalplan._yaml import write_text_atomic

    path = tmp_path / "models.txt"
    path.write_text("old\n")

    def crash(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(basu.os, "replace", crash)
    with pytest.raises(ConfigError, match=r"models\.txt: cannot write the file \(No space left on device\)"):
        write_text_atomic(path, "new\n" * 1000, overwrite=True, error=ConfigError)
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["models.txt"]


def test_a_file_created_meanwhile_is_not_replaced(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import causalplan.objects.basu2025 as basu
    from causalplan._yaml import write_text_atomic

    path = tmp_path / "models.txt"
    real_open = os.open

    def racing_open(p: object, *args: object, **kwargs: object) -> int:
        path.write_text("someone else's\n")  # appears between the check and the rename
        return real_open(p, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(basu.os, "open", racing_open)
    with pytest.raises(ConfigError, match="exists"):
        write_text_atomic(path, "mine\n", overwrite=False, error=ConfigError)
    assert path.read_text() == "someone else's\n" and sorted(p.name for p in tmp_path.iterdir()) == ["models.txt"]


# ----- --temperature and --seed as `run` checks them ---------------------------------------------
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-3"])
def test_a_bad_temperature_is_one_line(value: str, tmp_path: Path) -> None:
    out = tmp_path / "m.txt"
    one_error(CliRunner().invoke(app, _elicit(tmp_path, "--temperature", value, "--out", str(out))),
               "temperature=", "must be a number ≥ 0 or null")
    assert not out.exists() and not (tmp_path / "m.elicit.json").exists()


def test_the_temperature_message_is_runs(tmp_path: Path) -> None:
    """One declaration (planners/options.py): the same words as `causalplan run --temperature nan`."""
    run = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "assembly", "--planner", "llm",
                                   "--llm", f"scripted:{_answers(tmp_path)}", "--temperature", "nan"])
    elicit = CliRunner().invoke(app, _elicit(tmp_path, "--temperature", "nan"))
    assert one_error(run).partition("temperature=")[2] == one_error(elicit).partition("temperature=")[2]


@pytest.mark.parametrize("value", ["-5", "-1", str(2**63)])
def test_a_bad_seed_is_one_line(value: str, tmp_path: Path) -> None:
    out = tmp_path / "m.txt"
    one_error(CliRunner().invoke(app, _elicit(tmp_path, "--seed", value, "--out", str(out))), "--seed")
    assert not out.exists()


def test_the_library_checks_the_temperature_too(tmp_path: Path) -> None:
    from causalplan.llm import ScriptedBackend
    from causalplan.llm.elicit import elicit_causal_model
    from causalplan.objects import load_object

    with pytest.raises(ConfigError, match=r"temperature=nan: must be a number ≥ 0 or null"):
        elicit_causal_model(load_object("wall_lamp"), "assembly", ScriptedBackend(ANSWERS), temperature=float("nan"))


# ----- the basu2025 data folder (defect 3 of the same probe) -------------------------------------
MANIFEST = (
    "| file | object | task | kind | models |\n|---|---|---|---|---|\n| assembly/w.txt | wall_lamp | assembly | crowd | 1 |\n"
)
CROWD = ["run", "--object", "wall_lamp", "--task", "assembly", "--causal-model", "crowd#1"]


def _data_dir(tmp: Path, readme: bytes | None = None) -> Path:
    folder = tmp / "basu"
    (folder / "assembly").mkdir(parents=True)
    (folder / "README.md").write_bytes(MANIFEST.encode() if readme is None else readme)
    (folder / "assembly" / "w.txt").write_text("lampbody,lightbulb\n")
    return folder


@pytest.mark.parametrize(
    ("readme", "fragment"),
    [
        (b"\xff\xfe", "not UTF-8 text"),
        (b"\xff\xfe|\x00 \x00f\x00i\x00l\x00e\x00", "not UTF-8 text"),  # UTF-16
        (b"| " * 600_000, "larger than 1 MiB"),
        (b"| /etc/passwd | wall_lamp | assembly | crowd | 1 |\n", "inside the data folder"),
        (b"| ../w.txt | wall_lamp | assembly | crowd | 1 |\n", "inside the data folder"),
        (b"| assembly/w.txt | wall_lamp | cooking | crowd | 1 |\n", "task 'cooking'"),
        (b"\x00\x00\x00", "no manifest table"),
    ],
    ids=["utf16-bom", "utf16", "huge", "absolute", "dotdot", "task", "nul"],
)
def test_a_bad_manifest_is_one_line_naming_it(
    readme: bytes, fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _data_dir(tmp_path, readme)
    monkeypatch.setenv("CAUSALPLAN_BASU2025_DIR", str(folder))
    line = one_error(CliRunner().invoke(app, CROWD), str(folder / "README.md"), fragment)
    assert "root:" not in line  # a file outside the folder is not read


def test_a_manifest_with_a_bom_is_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAUSALPLAN_BASU2025_DIR", str(_data_dir(tmp_path, b"\xef\xbb\xbf" + MANIFEST.encode())))
    result = CliRunner().invoke(app, CROWD)
    assert result.exit_code == 0, result.stderr


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(b"\xff\xfe\x00", "not UTF-8 text"), (b"x" * 3_000_000 + b"\n", "is not of the form a,b"), (b"", "no causal model")],
    ids=["binary", "long-line", "empty"],
)
def test_a_bad_data_file_is_one_short_line(
    content: bytes, fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _data_dir(tmp_path)
    (folder / "assembly" / "w.txt").write_bytes(content)
    monkeypatch.setenv("CAUSALPLAN_BASU2025_DIR", str(folder))
    line = one_error(CliRunner().invoke(app, [*CROWD[:-1], "crowd"]), "w.txt", fragment)
    assert len(line) < 400


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs mkfifo")
def test_a_fifo_as_data_file_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = _data_dir(tmp_path)
    (folder / "assembly" / "w.txt").unlink()
    os.mkfifo(folder / "assembly" / "w.txt")
    monkeypatch.setenv("CAUSALPLAN_BASU2025_DIR", str(folder))
    one_error(CliRunner().invoke(app, CROWD), "w.txt", "not a regular file")
