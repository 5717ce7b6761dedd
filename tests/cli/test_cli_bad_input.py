"""Bad command lines: every vector exits with status 2 and one line on stderr, never a traceback.

Malformed and hostile input on the command line (typer's CliRunner runs the same error
boundary as the ``causalplan`` script: ``CausalplanGroup.main``); a few go through a real
subprocess as well.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
OBJ = FIXTURES / "bad_objects"
CFG = FIXTURES / "bad_configs"
HCM = FIXTURES / "bad_causal_models"

RUN = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord"]
LLM = [*RUN, "--planner", "llm"]

#: (id, argument vector, fragment of the one stderr line). ``{tmp}`` is a fresh folder.
CASES: list[tuple[str, list[str], str]] = [
    # numbers and choices of `run` (options declared by the planners)
    ("alpha-2", [*RUN, "--alpha", "2"], "alpha=2.0: must be a number between 0 and 1"),
    ("alpha-nan", [*RUN, "--alpha", "nan"], "alpha=nan: must be a number between 0 and 1"),
    ("alpha-negative", [*RUN, "--alpha", "-0.1"], "must be a number between 0 and 1"),
    ("alpha-text", [*RUN, "--alpha", "abc"], "Invalid value for '--alpha'"),
    ("beta-text", [*LLM, "--llm", "scripted:x.json", "--beta", "abc"], "beta"),
    ("beta-2", [*LLM, "--llm", "scripted:x.json", "--beta", "2"], "beta"),
    ("seed-negative", [*RUN, "--seed", "-1"], "Invalid value for '--seed'"),
    ("seed-text", [*RUN, "--seed", "abc"], "Invalid value for '--seed'"),
    ("runs-zero", [*RUN, "--runs", "0"], "Invalid value for '--runs'"),
    ("runs-negative", [*RUN, "--runs", "-5"], "Invalid value for '--runs'"),
    ("simulations-zero", [*RUN, "--planner", "pomcp", "--simulations", "0"], "simulations"),
    ("simulations-huge", [*RUN, "--planner", "pomcp", "--simulations", "999999999999999"],  # was a MemoryError
     "simulations=999999999999999: must be an integer between 1 and 1,048,576"),
    ("start-particles-huge", [*RUN, "--planner", "pomcp", "-o", "start_particles=99999999999"], "start_particles="),
    ("temperature-text", [*RUN, "--temperature", "warm"], "Invalid value for '--temperature'"),
    ("option-star", [*RUN, "-o", "prior=[*a]"], "prior"),
    ("option-no-equals", [*RUN, "-o", "novalue"], "'novalue' is not of the form key=value"),  # not key=*** (redact)
    ("option-no-key", [*RUN, "-o", "=3"], "=3"),
    ("option-unknown", [*RUN, "-o", "colour=red"], "colour"),
    ("option-alpha-2", [*RUN, "-o", "alpha=2"], "alpha=2"),
    ("prior-unknown", [*RUN, "--prior", "banana"], "banana"),
    ("planner-unknown", [*RUN, "--planner", "alphago"], "unknown planner 'alphago'"),
    ("planner-empty", [*RUN, "--planner", ""], "planner"),
    ("task-unknown", ["run", "--object", "wall_lamp", "--task", "cooking"], "Invalid value for '--task'"),
    ("task-missing", ["run", "--object", "wall_lamp"], "Missing option '--task'"),
    ("object-missing", ["run", "--task", "assembly"], "Missing option '--object'"),
    ("flag-unknown", [*RUN, "--turbo"], "No such option: --turbo"),
    # objects
    ("object-unknown", ["run", "--object", "lava_lamp", "--task", "assembly"], "unknown object 'lava_lamp'"),
    ("object-file-missing", ["run", "--object", "{tmp}/none.yaml", "--task", "assembly"], "none.yaml: no such object file"),
    ("object-duplicate-part", ["run", "--object", f"{OBJ}/duplicate_part.yaml", "--task", "assembly"], "duplicate key 'Cord'"),
    ("object-not-utf8", ["run", "--object", f"{OBJ}/not_utf8_latin1.yaml", "--task", "assembly"], "not UTF-8 text"),
    ("object-deep", ["run", "--object", f"{OBJ}/deep_nesting_lists.yaml", "--task", "assembly"], "nested more than 64"),
    # faults
    ("fault-not-a-fault", [*RUN[:-1], "Backplate"], "'Backplate' is not a fault location"),
    ("fault-unknown-part", [*RUN[:-1], "Bulb"], "'Bulb' is not a fault location"),
    ("fault-and-all-faults", [*RUN, "--all-faults"], "give --fault or --all-faults, not both"),
    ("fault-in-assembly", ["run", "--object", "wall_lamp", "--task", "assembly", "--fault", "Cord"],
     "--fault is for troubleshooting"),
    # causal models
    ("causal-model-unknown", [*RUN, "--causal-model", "nobody"], "nobody"),
    ("causal-model-missing-file", [*RUN, "--causal-model", "{tmp}/missing.txt"], "no such file"),
    ("causal-model-missing-file-line", [*RUN, "--causal-model", "{tmp}/missing.txt:3"], "no such file"),
    ("causal-model-not-utf8", [*RUN, "--causal-model", f"{HCM}/not_utf8.txt"], "not_utf8.txt: not UTF-8 text"),
    ("causal-model-utf16", [*RUN, "--causal-model", f"{HCM}/utf16.txt"], "utf16.txt: not UTF-8 text"),
    ("causal-model-unknown-part", [*RUN, "--causal-model", f"{HCM}/unknown_part.txt:2"], "'bulb' is not a part of wall_lamp"),
    ("causal-model-bad-edge", [*RUN, "--causal-model", f"{HCM}/bad_edge.txt"], "is not of the form a,b"),
    # LLM backends (nothing is loaded or called)
    ("scripted-not-utf8", [*LLM, "--llm", f"scripted:{CFG}/not_utf8_answers.json"], "not UTF-8"),
    ("scripted-missing", [*LLM, "--llm", "scripted:{tmp}/none.json"], "none.json"),
    ("llm-unknown-spec", [*LLM, "--llm", "telepathy:x"], "telepathy"),
    ("llm-missing-gguf", [*LLM, "--llm", "{tmp}/none.gguf"], "none.gguf"),
    ("base-url-bad-port", [*LLM, "--llm", "openai:x", "--base-url", "http://u:pw@h:abc/v1"],  # was a traceback
     "option base_url='http://***@h:abc/v1': not a URL"),
    ("base-url-bad-ipv6", [*LLM, "--llm", "openai:x", "--base-url", "http://[::1"], "not a URL"),
    ("base-url-no-scheme", [*LLM, "--llm", "openai:x", "--base-url", "localhost:8000"], "must be an http:// or https:// URL"),
    # show / objects / references
    ("show-missing-argument", ["show"], "Missing argument 'OBJECT'"),
    ("show-unknown", ["show", "lava_lamp"], "unknown object 'lava_lamp'"),
    ("show-missing-file", ["show", "{tmp}/none.yaml"], "no such object file"),
    ("show-folder", ["show", "{tmp}"], "no such object file"),
    ("show-duplicate-part", ["show", f"{OBJ}/duplicate_part.yaml"], "duplicate key 'Cord' (first on line 7)"),
    ("show-not-utf8", ["show", f"{OBJ}/not_utf8_utf16.yaml"], "not UTF-8 text"),
    ("show-newline-name", ["show", f"{OBJ}/newline_part_name.yaml"], "newlines or other control characters"),
    ("show-too-many-parts", ["show", f"{OBJ}/too_many_parts.yaml"], "at most 64 items"),
    ("show-long-function", ["show", f"{OBJ}/part_function_too_long.yaml"], "at most 2,000 characters"),
    ("show-many-part-names", ["show", f"{OBJ}/unknown_part_among_many.yaml"], "… and 54 more"),
    ("objects-extra-argument", ["objects", "extra"], "unexpected extra argument"),
    ("references-alpha-2", ["references", "--alpha", "2"], "must be a number between 0 and 1"),
    ("references-alpha-nan", ["references", "--alpha", "nan"], "must be a number between 0 and 1"),
    # experiment run
    ("experiment-missing-config", ["experiment", "run"], "Missing argument"),
    ("experiment-unknown-preset", ["experiment", "run", "lava"], "unknown preset 'lava'"),
    ("experiment-missing-file", ["experiment", "run", "{tmp}/none.yaml"], "none.yaml"),
    ("experiment-huge-grid", ["experiment", "run", f"{CFG}/runs_huge.yaml", "--store", "{tmp}/s.sqlite"], "at most 1,000,000"),
    ("experiment-not-utf8", ["experiment", "run", f"{CFG}/not_utf8_latin1.yaml", "--store", "{tmp}/s.sqlite"], "not UTF-8"),
    ("experiment-duplicate-key", ["experiment", "run", f"{CFG}/duplicate_top_key.yaml", "--store", "{tmp}/s.sqlite"],
     "duplicate key 'planners'"),
    ("experiment-greedy-alpha-2", ["experiment", "run", f"{CFG}/greedy_alpha_2.yaml", "--store", "{tmp}/s.sqlite"],
     "alpha=2"),
    ("experiment-store-in-proc", ["experiment", "run", f"{CFG}/../../../src/causalplan/experiments/presets/quick.yaml",
                                  "--store", "/proc/nope/x.sqlite"], "--store /proc/nope/x.sqlite: cannot create"),
    ("experiment-executor", ["experiment", "run", "quick", "--executor", "fibers"], "--executor"),
    ("experiment-workers-zero", ["experiment", "run", "quick", "--workers", "0"], "Invalid value for '--workers'"),
    # report
    ("report-missing-argument", ["report"], "Missing argument 'STORE'"),
    ("report-missing-store", ["report", "{tmp}/none.sqlite"], "none.sqlite: no such results store"),
    ("report-text-file", ["report", "{tmp}/text.sqlite"], "not a causalplan results store"),
    ("report-empty-file", ["report", "{tmp}/empty.sqlite"], "not a causalplan results store"),
    ("report-folder", ["report", "{tmp}"], "no such results store (it is a folder)"),
    ("report-foreign-sqlite", ["report", "{tmp}/foreign.sqlite"], "not a causalplan results store (it has no experiments table)"),
    ("report-max-log-negative", ["report", "{tmp}/none.sqlite", "--max-log-episodes", "-1"], "--max-log-episodes"),
    ("report-unknown-experiment", ["report", "{store}", "--experiment", "nope", "--out", "{tmp}/r"], "no experiment 'nope'"),
    ("report-out-in-proc", ["report", "{store}", "--out", "/proc/nope/report"], "--out /proc/nope/report: cannot write"),
    ("report-out-is-a-file", ["report", "{store}", "--out", "{tmp}/text.sqlite"], "cannot write the report there"),
    # hostile files and numbers (a probe of this session: each was a traceback, a hang or gigabytes)
    ("config-dev-zero", ["experiment", "run", "/dev/zero", "--store", "{tmp}/s.sqlite"], "not a regular file"),
    ("config-fifo", ["experiment", "run", "{tmp}/fifo.yaml", "--store", "{tmp}/s.sqlite"], "not a regular file"),
    ("config-alias-bomb", ["experiment", "run", "{tmp}/lol.yaml", "--store", "{tmp}/s.sqlite"],
     "more than 1,000,000 values once its aliases (*name) are expanded"),
    ("object-alias-bomb", ["show", "{tmp}/lol.yaml"], "once its aliases (*name) are expanded"),
    ("config-huge-int", ["experiment", "run", "{tmp}/bigint.yaml", "--store", "{tmp}/s.sqlite"],
     "line 5: integer of 5,001 characters is too long"),
    ("config-range-huge-int", ["experiment", "run", "{tmp}/range.yaml", "--store", "{tmp}/s.sqlite"],
     "alpha.stop: must be a finite number"),
    ("config-runs-true", ["experiment", "run", "{tmp}/runs_true.yaml", "--store", "{tmp}/s.sqlite"],
     "runs: Input should be a valid integer"),
    ("config-label-newline", ["experiment", "run", "{tmp}/label.yaml", "--store", "{tmp}/s.sqlite"],
     "a label cannot contain newlines"),
    ("option-huge-int", [*RUN, "-o", "alpha=1" + "0" * 5000], "integer of 5,001 characters is too long"),
    ("option-true-for-a-number", [*RUN, "-o", "alpha=true"], "alpha=True: must be a number between 0 and 1 (true / false"),
    ("option-text-for-a-number", [*RUN, "-o", 'alpha="0.5"'], "(a number, not text)"),
    ("option-1-for-a-flag", [*RUN, "-o", "evolve=1"], "evolve=1: must be true or false"),
    ("pomcp-horizon-past-int64", [*RUN, "--planner", "pomcp", "-o", "simulations=1", "-o", "horizon=9223372036854775808"],
     "at most 9,223,372,036,854,775,807"),  # a numba TypingError before
    ("crowd-k-huge", [*RUN, "--causal-model", "crowd#" + "9" * 5000], "K of crowd#K must be a whole number"),
    ("object-name-too-long", ["show", "q" * 300], "File name too long"),
    ("object-file-name-too-long", ["run", "--object", "q" * 300 + ".yaml", "--task", "assembly"], "File name too long"),
    ("report-name-too-long", ["report", "/tmp/" + "q" * 300 + ".sqlite"], "File name too long"),
    ("store-symlink-loop", ["experiment", "run", "{tmp}/ok.yaml", "--store", "{tmp}/loop1.sqlite"], "Symlink loop"),
    ("experiment-foreign-store", ["experiment", "run", "{tmp}/ok.yaml", "--store", "{tmp}/foreign.sqlite"],
     "is not a causalplan results store (it holds the tables t and no migrations table)"),
    ("report-look-alike-store", ["report", "{tmp}/lookalike.sqlite"],
     "not a causalplan results store (it has no migrations table)"),
    # the group
    ("command-unknown", ["fly"], "No such command 'fly'"),
    ("top-flag-unknown", ["--nope"], "No such option: --nope"),
]


def _store(folder: Path) -> Path:
    """A small real results store (wall lamp assembly, greedy, one run)."""
    from causalplan.experiments import run_experiment, validate_config

    store = folder / "real.sqlite"
    if not store.exists():
        exp = validate_config({"name": "tiny", "objects": ["wall_lamp"], "tasks": ["assembly"],
                               "planners": [{"name": "greedy"}], "runs": 1})
        run_experiment(exp, store, workers=1, progress=False)
    return store


OK_CONFIG = "name: t\nobjects: [wall_lamp]\ntasks: [assembly]\nplanners: [{name: greedy}]\n"


def _hostile_files(tmp: Path) -> None:
    import os

    levels = "abcdefghi"
    bomb = ['&a ["x","x","x","x","x","x","x","x","x"]'] + [f"&{c} [" + ",".join([f"*{levels[i]}"] * 9) + "]"
                                                            for i, c in enumerate(levels[1:])]
    (tmp / "lol.yaml").write_text(OK_CONFIG + f"alpha: [[{', '.join(bomb)}]]\n", encoding="utf-8")  # 444 bytes, 9^9 values
    (tmp / "bigint.yaml").write_text(OK_CONFIG + "runs: 1" + "0" * 5000 + "\n", encoding="utf-8")
    (tmp / "range.yaml").write_text(OK_CONFIG + "alpha: {start: 0, stop: 1" + "0" * 400 + ", step: 1}\n", encoding="utf-8")
    (tmp / "runs_true.yaml").write_text(OK_CONFIG + "runs: true\n", encoding="utf-8")
    (tmp / "label.yaml").write_text(OK_CONFIG.replace("{name: greedy}", '{name: greedy, label: "a\\nb"}'), encoding="utf-8")
    (tmp / "ok.yaml").write_text(OK_CONFIG + "runs: 1\n", encoding="utf-8")
    if not (tmp / "fifo.yaml").exists():
        os.mkfifo(tmp / "fifo.yaml")
        (tmp / "loop1.sqlite").symlink_to(tmp / "loop2.sqlite")
        (tmp / "loop2.sqlite").symlink_to(tmp / "loop1.sqlite")
    if not (tmp / "lookalike.sqlite").exists():
        with sqlite3.connect(tmp / "lookalike.sqlite") as conn:
            conn.execute("CREATE TABLE experiments (x)")
            conn.execute("CREATE TABLE episodes (y)")


def _vector(args: list[str], tmp: Path) -> list[str]:
    if any("{store}" in a for a in args):
        args = [a.replace("{store}", str(_store(tmp))) for a in args]
    _hostile_files(tmp)
    (tmp / "text.sqlite").write_text("not a database\n", encoding="utf-8")
    (tmp / "empty.sqlite").write_bytes(b"")
    if not (tmp / "foreign.sqlite").exists():
        with sqlite3.connect(tmp / "foreign.sqlite") as conn:
            conn.execute("CREATE TABLE t (x)")
    return [a.replace("{tmp}", str(tmp)) for a in args]


def test_the_probe_set_has_59_vectors_or_more() -> None:
    assert len(CASES) >= 59
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("args", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_command_line_is_one_line_with_exit_status_2(
    args: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    before = {p.name for p in tmp_path.iterdir()}
    result = CliRunner().invoke(app, _vector(args, tmp_path))
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in result.output
    if args[0] == "report":  # a report of a bad store writes nothing
        made = {"text.sqlite", "empty.sqlite", "foreign.sqlite", "real.sqlite", "real.sqlite-wal", "real.sqlite-shm",
                *HOSTILE_FILES}
        assert {p.name for p in tmp_path.iterdir()} - before <= made


HOSTILE_FILES = {"lol.yaml", "bigint.yaml", "range.yaml", "runs_true.yaml", "label.yaml", "ok.yaml", "fifo.yaml",
                 "loop1.sqlite", "loop2.sqlite", "lookalike.sqlite"}


def test_another_programs_database_is_left_as_it_was(tmp_path: Path) -> None:
    """Neither adopted as a store (tables added, switched to WAL) nor changed by a failing report."""
    db = tmp_path / "shop.sqlite"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE customers (name)")
        conn.execute("INSERT INTO customers VALUES ('ada')")
    before = db.read_bytes()
    (tmp_path / "ok.yaml").write_text(OK_CONFIG + "runs: 1\n", encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(tmp_path / "ok.yaml"), "--store", str(db)])
    assert result.exit_code == 2 and "not a causalplan results store (it holds the tables customers" in result.stderr
    for args in (["report", str(db)], ["failures", str(db)], ["assist", "--list", "--store", str(db)]):
        assert CliRunner().invoke(app, args).exit_code == 2, args
    assert db.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["ok.yaml", "shop.sqlite"]


@pytest.mark.parametrize("change", [
    "UPDATE episodes SET trajectory = '{bad'",
    "UPDATE episodes SET reward_pct = 'abc'",
    "UPDATE experiments SET config = '[]'",
    """UPDATE experiments SET config = '{"planners": "x"}'""",
])
def test_a_hand_damaged_row_is_one_line_for_report_and_failures(change: str, tmp_path: Path) -> None:
    store = _store(tmp_path)
    with sqlite3.connect(store) as conn:
        conn.execute(change)
    for args in (["report", str(store), "--out", str(tmp_path / "r")], ["failures", str(store)]):
        result = CliRunner().invoke(app, args)
        if result.exit_code == 0 and args[0] == "failures":  # it reads only the LLM episodes' rows (none here)
            continue
        lines = result.stderr.strip().splitlines()
        assert result.exit_code == 2 and len(lines) == 1 and "a stored value cannot be read" in lines[0], result.output


def test_every_command_has_a_help_page() -> None:
    """Help texts are plain: `show`'s docstring names ``[/bold]``, which rich read as markup (a MarkupError)."""
    for command in (["objects"], ["show"], ["references"], ["planners"], ["backends"], ["run"], ["elicit"], ["failures"],
                    ["report"], ["assist"], ["serve"], ["experiment"], ["experiment", "run"], []):
        result = CliRunner().invoke(app, [*command, "--help"])
        assert result.exit_code == 0 and "Usage:" in result.output, (command, result.output)


@pytest.mark.parametrize("url", ["http://u:pw@h:abc/v1", "http://[::1"])
def test_a_bad_openai_base_url_from_the_environment_is_one_line(url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_BASE_URL", url)
    result = CliRunner().invoke(app, [*LLM, "--llm", "openai:x"])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: openai backend: base URL ") and "not a valid URL" in lines[0], lines
    assert "pw@" not in result.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["run", "--object", "wall_lamp", "--task", "assembly", "--seed", "-1"],
        ["show", str(OBJ / "not_utf8_latin1.yaml")],
        ["report", str(OBJ / "empty_file.yaml")],
    ],
    ids=["seed", "not-utf8", "report-not-a-store"],
)
def test_the_installed_entry_point_has_the_same_boundary(args: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "causalplan", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_report_never_writes_into_a_file_that_is_not_a_store(tmp_path: Path) -> None:
    path = tmp_path / "notes.sqlite"
    path.write_bytes(b"x")
    result = CliRunner().invoke(app, ["report", str(path)])
    assert result.exit_code == 2
    assert path.read_bytes() == b"x" and not list(tmp_path.glob("notes.sqlite-*"))


def test_a_read_only_store_with_work_left_is_one_line(tmp_path: Path) -> None:
    """The claim is the first write: it was a 91-line OperationalError traceback plus a lease warning."""
    (tmp_path / "ok.yaml").write_text(OK_CONFIG + "runs: 3\n", encoding="utf-8")
    store = tmp_path / "s.sqlite"
    assert CliRunner().invoke(app, ["experiment", "run", str(tmp_path / "ok.yaml"), "--store", str(store),
                                    "--limit", "1", "--no-progress"]).exit_code == 0
    read_only = f"sqlite:///file:{store}?mode=ro&uri=true"  # as a read-only file opens (root ignores file modes)
    result = CliRunner().invoke(app, ["experiment", "run", str(tmp_path / "ok.yaml"), "--store", read_only, "--no-progress"])
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and "cannot be written" in lines[0], result.stderr
    assert "Traceback" not in result.output
