"""Every reader of a user file is capped: a file of causal models (``--causal-model FILE``, the published files,
``serve --files`` models) at 16 MiB and 10,000 lines, ``FILE:LINE`` read line by line up to its line (a 200 MB
file's first line costs no more memory than a small file's), and ``scripted:FILE`` at 64 MiB — each a one-line
error naming the file and the limit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from causalplan import _yaml
from causalplan._yaml import read_text_file, read_text_line
from causalplan.errors import BackendError, ConfigError, ObjectFileError
from causalplan.limits import MAX_MODELS_FILE_BYTES, MAX_MODELS_FILE_LINES, MAX_SCRIPT_BYTES
from causalplan.objects import Task, load_object, read_causal_models
from causalplan.objects.basu2025 import read_causal_model
from causalplan.objects.sources import resolve_causal_model

WALL = load_object("wall_lamp")
SRC = Path(__file__).resolve().parents[2] / "src"


def _sparse(path: Path, head: str, size: int) -> Path:
    """``head`` then NUL bytes up to ``size`` (a sparse file: no disk, no time), NUL being valid UTF-8."""
    path.write_text(head, encoding="utf-8")
    with path.open("r+b") as f:
        f.truncate(size)
    return path


def test_a_models_file_past_the_limit_is_one_error_naming_it(tmp_path: Path) -> None:
    big = tmp_path / "big.txt"
    big.write_text("Cord,Cord|Lightbulb,Lightbulb\n" * (MAX_MODELS_FILE_BYTES // 30 + 10), encoding="utf-8")
    with pytest.raises(ObjectFileError, match=r"big.txt: the file is larger than 16 MiB"):
        read_causal_models(big, WALL, Task.TROUBLESHOOTING)
    with pytest.raises(ObjectFileError, match=r"larger than 16 MiB"):
        resolve_causal_model(WALL, Task.TROUBLESHOOTING, str(_sparse(tmp_path / "huge.txt", "Cord,Cord\n", 1 << 30)))


def test_a_models_file_of_too_many_lines_is_refused(tmp_path: Path) -> None:
    many = tmp_path / "many.txt"
    many.write_text("\n" * (MAX_MODELS_FILE_LINES + 1), encoding="utf-8")  # 10,001 empty models in 10 KB
    with pytest.raises(ObjectFileError, match=r"10,001 lines, more than the 10,000 models"):
        read_causal_models(many, WALL, Task.TROUBLESHOOTING)
    many.write_text("\n" * MAX_MODELS_FILE_LINES, encoding="utf-8")
    assert len(read_causal_models(many, WALL, Task.TROUBLESHOOTING)) == MAX_MODELS_FILE_LINES


def test_file_line_reads_up_to_its_line(tmp_path: Path) -> None:
    path = _sparse(tmp_path / "big.txt", "\ufeffCord,Cord\nLightbulb,Lightbulb|Cord,Cord\r\n", 40 << 20)  # past the cap
    assert {a.label for a in read_causal_model(path, WALL, Task.TROUBLESHOOTING, 1).attributes} == {"Cord"}
    assert {a.label for a in read_causal_model(path, WALL, Task.TROUBLESHOOTING, 2).attributes} == {"Cord", "Lightbulb"}
    with pytest.raises(ObjectFileError, match=r"line 3 is past the first 16 MiB of the file"):
        read_causal_model(path, WALL, Task.TROUBLESHOOTING, 3)
    with pytest.raises(ConfigError, match=r"no line 10001; a causal-model file has at most 10,000 lines"):
        read_causal_model(path, WALL, Task.TROUBLESHOOTING, MAX_MODELS_FILE_LINES + 1)
    small = tmp_path / "small.txt"
    small.write_text("Cord,Cord\n\nLightbulb,Lightbulb", encoding="utf-8")
    assert read_causal_model(small, WALL, Task.TROUBLESHOOTING, 2).attributes == frozenset()  # a blank line
    with pytest.raises(ConfigError, match=r"no line 4; the file has 3 lines"):
        read_causal_model(small, WALL, Task.TROUBLESHOOTING, 4)
    small.write_bytes(b"Cord,Cord\n\xff\n")
    with pytest.raises(ObjectFileError, match=r"not UTF-8 text \(byte 0xff at offset 10\)"):
        read_causal_model(small, WALL, Task.TROUBLESHOOTING, 2)


#: A child that resolves ``FILE:1`` and reports its peak resident memory.
_PEAK = """
import json, sys
from causalplan.objects import Task, load_object
from causalplan.objects.sources import resolve_causal_model
model = resolve_causal_model(load_object("wall_lamp"), Task.TROUBLESHOOTING, sys.argv[1] + ":1")
peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")) // 1024
print(json.dumps({"labels": sorted(a.label for a in model.attributes), "peak_mb": peak}))
"""


def test_file_line_of_a_300_mb_file_takes_the_memory_of_a_small_one(tmp_path: Path) -> None:
    if not Path("/proc/self/status").is_file():
        pytest.fail("this test reads the peak memory from /proc (Linux)")
    small = tmp_path / "small.txt"
    small.write_text("Cord,Cord\n", encoding="utf-8")
    big = _sparse(tmp_path / "big.txt", "Cord,Cord\n", 300 << 20)
    peaks = {}
    for path in (small, big):
        proc = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True, text=True, timeout=300,
                              env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"})
        assert proc.returncode == 0, proc.stderr
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert result["labels"] == ["Cord"]
        peaks[path.name] = result["peak_mb"]
    assert peaks["big.txt"] < peaks["small.txt"] + 32, peaks  # the old reader: 300 MB read whole, 900+ MB peak


_TEXTS = st.text(alphabet=st.sampled_from(list("ab,|\r\n\u2028\x85 é")), max_size=60)


@settings(max_examples=300, deadline=None)
@given(text=_TEXTS, bom=st.booleans(), chunk=st.integers(1, 7))
def test_read_text_line_agrees_with_splitlines(tmp_path_factory: pytest.TempPathFactory, text: str, bom: bool,
                                               chunk: int) -> None:
    """Line k as :meth:`str.splitlines` of the whole file gives it, whatever the reads' size (a CR LF, a
    two-byte character or the BOM split between two reads)."""
    path = tmp_path_factory.mktemp("lines") / "f.txt"
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode("utf-8"))
    whole = read_text_file(path, ObjectFileError, encoding="utf-8-sig").splitlines()
    old, _yaml._CHUNK = _yaml._CHUNK, chunk
    try:
        for k in range(1, len(whole) + 2):
            got, count = read_text_line(path, ObjectFileError, k, max_bytes=1 << 20, encoding="utf-8-sig")
            assert got == (whole[k - 1] if k <= len(whole) else None)
            assert count == (k if k <= len(whole) else len(whole))
    finally:
        _yaml._CHUNK = old


def test_a_scripted_file_past_the_limit_is_one_error(tmp_path: Path) -> None:
    from causalplan.llm.backends.scripted import ScriptedBackend

    path = _sparse(tmp_path / "answers.json", '["a"]', MAX_SCRIPT_BYTES + 1)
    with pytest.raises(BackendError, match=r"answers.json: the file is larger than 64 MiB"):
        ScriptedBackend.from_file(path)


def test_the_command_line_says_one_line(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from causalplan.cli import app
    from cli_helpers import one_error

    huge = _sparse(tmp_path / "huge.txt", "Cord,Cord\n", 1 << 30)
    args = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb", "--planner", "llm+hcm",
            "--llm", "scripted:" + str(_sparse(tmp_path / "a.json", "[]", 100 << 20))]
    one_error(CliRunner().invoke(app, [*args, "--causal-model", f"{huge}:1"]), "a.json: the file is larger than 64 MiB")
    args = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb", "--planner", "greedy"]
    one_error(CliRunner().invoke(app, [*args, "--causal-model", f"{huge}:2"]), "huge.txt: line 2 is past the first 16 MiB")
