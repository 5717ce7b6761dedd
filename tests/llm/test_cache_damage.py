"""A damaged, foreign or unusable LLM response cache is one line, never a traceback, and loses nothing.

The decisions (module docstring of :mod:`causalplan.llm.cache`): a file the user named
(``cache_path``) is never touched — one ``error:`` line, exit status 2; the default file
(``$CAUSALPLAN_CACHE_DIR/llm_cache.sqlite``) is set aside as ``*.damaged-<timestamp>`` with one
``warning:`` line and the run goes on with an empty cache; a cache that cannot be written is an
error either way (no silent fallback to running uncached).
"""

from __future__ import annotations

import json
import os
import sqlite3
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import BackendError, ConfigError
from causalplan.llm.backends.base import GenerationSettings, LLMRequest, LLMResponse, Message
from causalplan.llm.cache import ResponseCache
from cli_helpers import one_error

ANSWER = json.dumps({"reasoning": "x", "next_step": {"action": "Replace", "parts": ["Cord"]}})


def _request(i: int) -> LLMRequest:
    return LLMRequest(messages=(Message(role="user", content=f"question {i} " + "x" * 2000),),
                      settings=GenerationSettings(), sample_index=i)


def _healthy_cache(path: Path, entries: int = 200) -> Path:
    cache = ResponseCache(path, set_aside=False)
    for i in range(entries):
        cache.put(f"key{i}", "scripted", "m", _request(i), LLMResponse(text=f"answer {i}"))
    cache.close()
    return path


def _garbage(path: Path) -> None:
    path.write_bytes(b"garbage!")


def _truncated(path: Path) -> None:
    _healthy_cache(path)
    with path.open("r+b") as f:
        f.truncate(5000)


def _foreign(path: Path) -> None:
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE responses (a)")
    db.execute("INSERT INTO responses VALUES ('precious')")
    db.commit()
    db.close()


def _foreign_with_migrations(path: Path) -> None:  # what the old code left in a foreign file
    _foreign(path)
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE _migrations (name TEXT PRIMARY KEY, applied_at REAL)")
    db.commit()
    db.close()


def _other_app(path: Path) -> None:
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id INTEGER PRIMARY KEY, data TEXT)")
    db.commit()
    db.close()


DAMAGE = {"garbage": _garbage, "truncated": _truncated, "foreign": _foreign,
          "foreign-migrations": _foreign_with_migrations, "other-app": _other_app}


def _run_args(tmp: Path, *extra: str, command: str = "run") -> list[str]:
    answers = tmp / "answers.json"
    answers.write_text(json.dumps([ANSWER]))
    if command == "assist":
        return ["assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "llm",
                "--llm", f"scripted:{answers}", "--store", str(tmp / "assist.sqlite"), "--answers", "y",
                "-o", "cache=true", *extra]
    return ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord", "--planner", "llm",
            "--llm", f"scripted:{answers}", "-o", "cache=true", *extra]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


# ----- a file the user named is never touched ------------------------------------------------------
@pytest.mark.parametrize("damage", DAMAGE, ids=list(DAMAGE))
@pytest.mark.parametrize("command", ["run", "assist"])
def test_a_damaged_named_cache_is_one_line_and_left_as_it_is(
    damage: str, command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "default"))
    folder = tmp_path / "named"
    folder.mkdir()
    path = folder / "mine.sqlite"
    DAMAGE[damage](path)
    before = _snapshot(folder)
    result = CliRunner().invoke(app, _run_args(tmp_path, "-o", f"cache_path={path}", command=command))
    one_error(result, str(path), "delete or move it", "cache_path", "cache=false")
    assert _snapshot(folder) == before  # not renamed, not written to (not even the WAL journal mode)


def test_a_folder_as_cache_path_is_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, _run_args(tmp_path, "-o", f"cache_path={tmp_path}"))
    one_error(result, str(tmp_path), "not a regular file")


def test_a_cache_path_under_a_file_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "plain").write_text("keep me")
    result = CliRunner().invoke(app, _run_args(tmp_path, "-o", f"cache_path={tmp_path / 'plain' / 'c.sqlite'}"))
    one_error(result, "is a file, not a folder")
    assert (tmp_path / "plain").read_text() == "keep me"


# ----- the default file is set aside -----------------------------------------------------------------
@pytest.mark.parametrize("damage", DAMAGE, ids=list(DAMAGE))
def test_a_damaged_default_cache_is_set_aside_with_one_warning(
    damage: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "cache"
    folder.mkdir()
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(folder))
    path = folder / "llm_cache.sqlite"
    DAMAGE[damage](path)
    before = path.read_bytes()
    result = CliRunner().invoke(app, _run_args(tmp_path))
    assert result.exit_code == 0, (result.stdout, result.stderr)
    assert "Traceback" not in result.output
    # beside run's spend line ("LLM: paid …"), one warning
    warnings = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("LLM: paid ")]
    assert len(warnings) == 1 and warnings[0].startswith("warning: "), result.stderr
    assert str(path) in warnings[0] and "set aside as llm_cache.sqlite.damaged-" in warnings[0]
    (aside,) = [p for p in folder.iterdir() if ".damaged-" in p.name and not p.name.endswith(("-wal", "-shm"))]
    assert aside.read_bytes() == before  # nothing stored is lost
    assert len(ResponseCache(path, set_aside=False)) == 1  # a new, sound cache took the answer


def test_a_sound_default_cache_is_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "cache"
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(folder))
    _healthy_cache(folder / "llm_cache.sqlite", entries=3)
    result = CliRunner().invoke(app, _run_args(tmp_path))
    assert result.exit_code == 0, result.stderr
    # nothing on stderr but, where there is one, run's spend line (scripted answers without tokens have none)
    assert [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("LLM: paid ")] == []
    assert len(ResponseCache(folder / "llm_cache.sqlite", set_aside=False)) == 4
    assert not [p for p in folder.iterdir() if ".damaged-" in p.name]


def test_a_cache_dir_that_is_a_file_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    plain = tmp_path / "cachefile"
    plain.write_text("keep me")
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(plain))
    one_error(CliRunner().invoke(app, _run_args(tmp_path)), str(plain), "is a file, not a folder", "CAUSALPLAN_CACHE_DIR")
    assert plain.read_text() == "keep me"


# ----- a cache that cannot be written is an error (no silent fallback) ----------------------------
@pytest.mark.skipif(sys.platform == "win32" or os.geteuid() == 0, reason="root writes read-only folders")
def test_a_read_only_cache_dir_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(folder))
    try:
        one_error(CliRunner().invoke(app, _run_args(tmp_path)), str(folder), "read-only", "cache=false")
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("where", ["folder", "file"])
def test_a_read_only_cache_is_one_line_even_as_root(
    where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As root (CI) permission bits do not stop writes: what access(2) says is what is checked."""
    import causalplan.llm.cache as cache_module

    folder = tmp_path / "ro"
    path = _healthy_cache(folder / "llm_cache.sqlite", entries=2)
    before = _snapshot(folder)
    target = folder if where == "folder" else path
    real = os.access
    monkeypatch.setattr(cache_module.os, "access", lambda p, mode: False if Path(p) == target else real(p, mode))
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(folder))
    one_error(CliRunner().invoke(app, _run_args(tmp_path)), str(path), "read-only", "cache=false")
    assert _snapshot(folder) == before


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_a_cache_that_cannot_be_created_is_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, _run_args(tmp_path, "-o", "cache_path=/proc/causalplan-cache.sqlite"))
    one_error(result, "/proc/causalplan-cache.sqlite")


# ----- damage found during a run ------------------------------------------------------------------------
def test_damage_found_during_a_run_sets_the_default_file_aside(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _healthy_cache(tmp_path / "llm_cache.sqlite")
    cache = ResponseCache(path, set_aside=True)
    path.write_bytes(path.read_bytes()[:8192])  # truncated under the open connection
    damaged = path.read_bytes()
    assert cache.get("key199") is None  # served by the fresh cache
    cache.put("k", "scripted", "m", _request(0), LLMResponse(text="again"))
    assert cache.get("k") is not None and len(cache) == 1
    (aside,) = [p for p in tmp_path.iterdir() if ".damaged-" in p.name and not p.name.endswith(("-wal", "-shm"))]
    assert aside.read_bytes()[:8192] == damaged[:8192]
    assert capsys.readouterr().err.count("warning: ") == 1


def test_damage_found_during_a_run_of_a_named_file_is_one_backend_error(tmp_path: Path) -> None:
    path = _healthy_cache(tmp_path / "mine.sqlite")
    cache = ResponseCache(path, set_aside=False)
    path.write_bytes(path.read_bytes()[:8192])
    before = path.read_bytes()
    with pytest.raises(BackendError, match=r"mine\.sqlite: the file is damaged .*delete or move it") as info:
        cache.get("key199")
    assert "\n" not in str(info.value)
    assert path.read_bytes() == before and not [p for p in tmp_path.iterdir() if ".damaged-" in p.name]


def test_an_unreadable_stored_answer_is_one_backend_error(tmp_path: Path) -> None:
    path = _healthy_cache(tmp_path / "mine.sqlite", entries=1)
    db = sqlite3.connect(path)
    db.execute("UPDATE responses SET response = 'not json' WHERE key = 'key0'")
    db.commit()
    db.close()
    with pytest.raises(BackendError, match="the stored answer key0… cannot be read"):
        ResponseCache(path, set_aside=False).get("key0")


def test_a_file_replaced_meanwhile_is_not_set_aside(tmp_path: Path) -> None:
    """Another process set the damaged file aside and started a new one: that one is not renamed."""
    path = _healthy_cache(tmp_path / "llm_cache.sqlite", entries=1)
    cache = ResponseCache(path, set_aside=True)
    cache._put_aside("test", (0, 0))  # the id of a file that is no longer there
    assert path.is_file() and not [p for p in tmp_path.iterdir() if ".damaged-" in p.name]
    assert len(cache) == 1


def test_the_library_raises_config_error_for_a_named_damaged_file(tmp_path: Path) -> None:
    _garbage(tmp_path / "x.sqlite")
    with pytest.raises(ConfigError, match=r"x\.sqlite: the file is damaged or not a causalplan response cache"):
        ResponseCache(tmp_path / "x.sqlite")


# ----- the other LLM input file: scripted answers (defect 2 of the same probe) ---------------------
@pytest.mark.parametrize("depth", [1000, 100_000])
def test_deeply_nested_scripted_answers_are_one_line(depth: int, tmp_path: Path) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text("[" * depth + "]" * depth)
    before = deep.read_bytes()
    args = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord", "--planner", "llm",
            "--llm", f"scripted:{deep}"]
    one_error(CliRunner().invoke(app, args), str(deep), "nested too deeply")
    assert deep.read_bytes() == before


def test_deeply_nested_json_lines_are_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "deep.jsonl"
    deep.write_text('"one answer"\n' + "[" * 100_000 + "]" * 100_000 + "\n")
    from causalplan.llm.backends.scripted import ScriptedBackend

    with pytest.raises(BackendError, match="nested too deeply"):
        ScriptedBackend.from_file(deep)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs mkfifo")
def test_a_fifo_as_scripted_answers_is_one_line_not_a_hang(tmp_path: Path) -> None:
    fifo = tmp_path / "answers.json"
    os.mkfifo(fifo)
    from causalplan.llm.backends.scripted import ScriptedBackend

    with pytest.raises(BackendError, match="not a regular file"):
        ScriptedBackend.from_file(fifo)
