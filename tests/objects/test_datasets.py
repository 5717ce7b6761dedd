"""`causalplan data get | list | path` against a mirror this test serves on 127.0.0.1 (no internet here).

The real URLs (raw.githubusercontent.com at the pinned commits) cannot be reached from these machines: the
mirror lays the same files out as BASE/REPOSITORY/COMMIT/PATH, and ``--base-url`` points the fetch at it.
"""

from __future__ import annotations

import csv
import hashlib
import http.server
import shutil
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.objects import datasets
from causalplan.objects.basu2025 import DATA_DIR_ENV, basu2025_files, data_dir
from causalplan.objects.datasets import DATA_HOME_ENV, DataError, Dataset, fetch, fetched_dir
from cli_helpers import one_error

runner = CliRunner()


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


@pytest.fixture
def serve() -> Iterator[Callable[[Path], str]]:
    """serve(folder) -> the base URL of an HTTP server on 127.0.0.1 (a free port) serving ``folder``."""
    servers = []

    def start(folder: Path) -> str:
        handler = lambda *a, **k: _Quiet(*a, directory=str(folder), **k)  # noqa: E731
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}"

    yield start
    for server in servers:
        server.shutdown()
        server.server_close()


def _mirror(root: Path, ds: Dataset, source: Path) -> None:
    """Lay a data set's files out as REPOSITORY/COMMIT/PATH under ``root``, copied from ``source``."""
    for f in ds.files:
        target = root / f.repository / f.commit / f.path
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source / f.file, target)


@pytest.fixture
def small(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Dataset, Path]:
    """A two-file data set declared for the test (its own sources and manifest), and the folder of its files."""
    files = tmp_path / "files"
    (files / "assembly").mkdir(parents=True)
    contents = {"assembly/one (Final).txt": "cord,lightbulb\n\nbackplate,lampbody\n", "assembly/two {x}.txt": "cord,lightbulb\n"}
    rows = []
    for name, text in contents.items():
        (files / name).write_text(text, encoding="utf-8")
        digest = hashlib.sha256(text.encode()).hexdigest()
        rows.append([name, "someone/repo", "a" * 40, f"data/{name}", digest, str(len(text.encode()))])
    sources = tmp_path / "sources.tsv"
    with sources.open("w", newline="", encoding="utf-8") as out:
        writer = csv.writer(out, delimiter="\t", lineterminator="\n")
        writer.writerow(["file", "repository", "commit", "path_in_repository", "sha256", "bytes"])
        writer.writerows(rows)
    manifest = tmp_path / "manifest.md"
    manifest.write_text("| file | object | task | kind | models |\n|---|---|---|---|---|\n"
                        "| assembly/one (Final).txt | wall_lamp | assembly | crowd | 2 |\n", encoding="utf-8")
    ds = Dataset("small", "a test data set", DATA_DIR_ENV, str(sources), str(manifest))
    monkeypatch.setitem(datasets.DATASETS, "small", ds)
    monkeypatch.setenv(DATA_HOME_ENV, str(tmp_path / "home"))
    return ds, files


def test_a_fetch_from_a_mirror_checks_every_file_and_writes_the_manifest(small, serve, tmp_path: Path) -> None:
    ds, files = small
    mirror = tmp_path / "mirror"
    _mirror(mirror, ds, files)
    seen = []
    folder = fetch("small", base_url=serve(mirror), progress=lambda f: seen.append(f.file))
    assert folder == tmp_path / "home" / "small" == fetched_dir("small")
    assert seen == ["assembly/one (Final).txt", "assembly/two {x}.txt"]  # names with spaces, parentheses, braces
    assert (folder / "assembly" / "two {x}.txt").read_text() == "cord,lightbulb\n"
    assert (folder / "README.md").read_text().startswith("| file |") and (folder / "SOURCES.tsv").is_file()
    assert datasets.verify("small") == []
    # the readers take the folder as they take $CAUSALPLAN_BASU2025_DIR's
    assert [f.path for f in basu2025_files(folder)] == ["assembly/one (Final).txt"]
    # a second fetch finds it intact and fetches nothing (the mirror is gone)
    shutil.rmtree(mirror)
    assert fetch("small", base_url="http://127.0.0.1:9") == folder


def test_a_file_whose_sha256_differs_is_one_line_and_nothing_is_kept(small, serve, tmp_path: Path) -> None:
    ds, files = small
    mirror = tmp_path / "mirror"
    _mirror(mirror, ds, files)
    damaged = mirror / "someone/repo" / ("a" * 40) / "data/assembly/two {x}.txt"
    damaged.write_text("cord,lightbulb\nX\n", encoding="utf-8")
    base = serve(mirror)
    result = runner.invoke(app, ["data", "get", "small", "--base-url", base])
    line = one_error(result, base, "two%20%7Bx%7D.txt", "SHA-256", "nothing of small was kept")
    assert ds.files[1].sha256[:12] in line
    home = tmp_path / "home"
    assert not fetched_dir("small").exists()
    assert [p.name for p in home.iterdir()] == []  # no staging folder, no partial file left behind


def test_an_offline_machine_gets_one_line_naming_the_url_and_the_variable(small, tmp_path: Path) -> None:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = runner.invoke(app, ["data", "get", "small", "--base-url", f"http://127.0.0.1:{port}"])
    one_error(result, f"http://127.0.0.1:{port}/someone/repo/", "cannot connect", DATA_DIR_ENV, "github.com/someone/repo")
    assert not fetched_dir("small").exists()
    with pytest.raises(DataError, match="HTTP 404"):  # a mirror without the files
        fetch("small", base_url=_empty_server(tmp_path))


def _empty_server(tmp_path: Path) -> str:
    """A server that answers 404 to every file (started for one call; daemon thread)."""
    (tmp_path / "empty").mkdir(exist_ok=True)
    handler = lambda *a, **k: _Quiet(*a, directory=str(tmp_path / "empty"), **k)  # noqa: E731
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}"


def test_unknown_data_set_and_list_and_path(small, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    one_error(runner.invoke(app, ["data", "get", "basu2024"]), "unknown data set 'basu2024'", "did you mean", "basu2025")
    listed = runner.invoke(app, ["data", "list"])
    assert listed.exit_code == 0, listed.output
    assert "basu2025 — " in listed.output and "39 files" in listed.output and "github.com/Semanti1/" in listed.output
    assert "not fetched (causalplan data get small)" in listed.output
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "nowhere"))
    missing = runner.invoke(app, ["data", "path", "basu2025"])
    assert missing.exit_code == 1 and "causalplan data get basu2025" in missing.stderr


def test_the_shipped_sources_cover_the_manifest_and_pin_each_file() -> None:
    """Every file the manifest names has a pinned source (repository, 40-hex commit, SHA-256), and no other."""
    ds = datasets.dataset("basu2025")
    from causalplan.objects.basu2025 import parse_manifest

    named = {f.path for f in parse_manifest(ds.manifest_text())}
    assert named <= {f.file for f in ds.files}
    assert len(ds.files) == 39 and ds.size == 108669
    for f in ds.files:
        assert len(f.commit) == 40 and len(f.sha256) == 64 and f.repository.startswith("Semanti1/")
    assert ds.files[0].url().startswith("https://raw.githubusercontent.com/Semanti1/object_assembly_stable_version/b3aa0a4")
    assert " " not in ds.files[0].url() and "(" not in ds.files[0].url()


def test_basu2025_from_a_mirror_of_the_authors_files_feeds_the_crowd_models(
    basu2025_dir: Path, serve, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real data set, every SHA-256 pinned, fetched from a mirror of the shared copy; then `crowd` reads it."""
    ds = datasets.dataset("basu2025")
    mirror = tmp_path / "mirror"
    _mirror(mirror, ds, basu2025_dir)
    monkeypatch.setenv(DATA_HOME_ENV, str(tmp_path / "home"))
    monkeypatch.delenv(DATA_DIR_ENV, raising=False)
    result = runner.invoke(app, ["data", "get", "basu2025", "--base-url", serve(mirror)])
    assert result.exit_code == 0, result.output
    assert "39 files" in result.output and "every SHA-256 checked" in result.output
    assert data_dir() == tmp_path / "home" / "basu2025"  # the fetched folder comes before ../shared
    shown = runner.invoke(app, ["data", "path", "basu2025"])
    assert shown.stdout.strip() == str(tmp_path / "home" / "basu2025")
    from causalplan.objects import load_object
    from causalplan.objects.sources import resolve_causal_models

    crowd = resolve_causal_models(load_object("flashlight"), "assembly", "crowd")
    assert len(crowd) == 100  # 99 non-empty models and one blank line, as the manifest counts them
    again = runner.invoke(app, ["data", "get", "basu2025"])
    assert again.exit_code == 0 and "already here" in again.output


def test_a_crowd_command_without_the_data_says_to_fetch_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "nowhere"))
    result = runner.invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy",
                                 "--causal-model", "crowd#1"])
    one_error(result, "causalplan data get basu2025", DATA_DIR_ENV)
