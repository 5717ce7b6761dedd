"""Data sets causalplan fetches on request (``causalplan data get NAME``), each file checked by its SHA-256.

The one data set is ``basu2025``: the causal-model files Basu et al. (2025) published in their public
repositories (expert, crowd-sourced, aggregate, ensemble and ChatGPT-made models). They carry no licence,
so causalplan ships only what names them — for each file the repository, the commit, the path in it, its
SHA-256 and size (``data/basu2025.sources.tsv``) and the manifest that maps each file to its object, task
and kind (``data/basu2025.manifest.md``) — and fetches the files themselves, with pooch, from
``raw.githubusercontent.com`` at those pinned commits.

A fetch goes to a fresh folder beside the target and is moved into place only once every file has arrived
and matched its SHA-256: a data set is either complete or absent, never half there, and a file that does
not match is not kept. The data sets live in the user data folder (:func:`data_home`:
``$CAUSALPLAN_DATA_DIR``, else platformdirs' user data folder of causalplan); the readers
(:func:`causalplan.objects.basu2025.data_dir`) look there after ``$CAUSALPLAN_BASU2025_DIR``.
"""

from __future__ import annotations

import csv
import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path, PurePosixPath
from urllib.parse import quote

from causalplan.digest import file_digest
from causalplan.errors import CausalplanError, did_you_mean

#: The environment variable naming the folder the data sets are fetched into (default: the user data folder).
DATA_HOME_ENV = "CAUSALPLAN_DATA_DIR"
#: Where the files are fetched from: ``BASE/REPOSITORY/COMMIT/PATH``.
GITHUB_RAW = "https://raw.githubusercontent.com"
#: Seconds one HTTP request may take.
TIMEOUT_S = 60.0


class DataError(CausalplanError):
    """A data set cannot be fetched (offline, a server's error, a file whose SHA-256 does not match)."""


@dataclass(frozen=True)
class DataFile:
    """One file of a data set: where it goes in the data set's folder, where it comes from, what it holds."""

    file: str  # relative to the data set's folder (POSIX separators)
    repository: str  # owner/name
    commit: str
    path: str  # inside the repository
    sha256: str
    bytes: int

    def url(self, base: str = GITHUB_RAW) -> str:
        return f"{base.rstrip('/')}/{self.repository}/{self.commit}/{quote(self.path)}"


@dataclass(frozen=True)
class Dataset:
    name: str
    description: str
    env: str  # the environment variable that names a folder of one's own instead
    sources: str  # package data (or an absolute path): the TSV of files
    manifest: str  # package data (or an absolute path): the README.md written into the folder (what the readers parse)

    @property
    def files(self) -> tuple[DataFile, ...]:
        return _files(self.sources)

    @property
    def size(self) -> int:
        return sum(f.bytes for f in self.files)

    @property
    def repositories(self) -> list[str]:
        return list(dict.fromkeys(f.repository for f in self.files))

    def manifest_text(self) -> str:
        return _package_text(self.manifest)


def _package_text(name: str) -> str:
    """A file of the package's data folder (an absolute path: that file, for a data set declared elsewhere)."""
    if Path(name).is_absolute():
        return Path(name).read_text(encoding="utf-8")
    return (resources.files("causalplan.objects") / "data" / name).read_text(encoding="utf-8")


@cache
def _files(sources: str) -> tuple[DataFile, ...]:
    rows = csv.DictReader(_package_text(sources).splitlines(), delimiter="\t")
    return tuple(DataFile(r["file"], r["repository"], r["commit"], r["path_in_repository"], r["sha256"], int(r["bytes"]))
                 for r in rows)


DATASETS: dict[str, Dataset] = {
    "basu2025": Dataset(
        "basu2025",
        "The causal models Basu et al. (2025) published: expert, crowd-sourced (one participant a line), "
        "aggregate, ensemble and ChatGPT-made, for assembly and troubleshooting",
        "CAUSALPLAN_BASU2025_DIR",
        "basu2025.sources.tsv",
        "basu2025.manifest.md",
    ),
}


def dataset(name: str) -> Dataset:
    found = DATASETS.get(name)
    if found is None:
        raise DataError(f"unknown data set {name!r}{did_you_mean(name, DATASETS)}; the data sets are {', '.join(DATASETS)}")
    return found


def data_home() -> Path:
    """The folder the data sets are fetched into: ``$CAUSALPLAN_DATA_DIR``, else the user data folder."""
    if os.environ.get(DATA_HOME_ENV):
        return Path(os.environ[DATA_HOME_ENV]).expanduser()
    import platformdirs

    return Path(platformdirs.user_data_dir("causalplan", appauthor=False))


def fetched_dir(name: str) -> Path:
    """Where ``causalplan data get NAME`` puts the data set (whether or not it is there)."""
    return data_home() / dataset(name).name


def is_fetched(name: str) -> bool:
    """The data set is in :func:`fetched_dir` (its manifest there: a fetch moves the folder in complete)."""
    return (fetched_dir(name) / "README.md").is_file()


def _check(folder: Path, ds: Dataset) -> list[str]:
    """The files of ``folder`` that are missing or do not match their SHA-256."""
    bad = []
    for f in ds.files:
        path = folder / f.file
        try:
            if file_digest(path) != f.sha256:
                bad.append(f"{f.file} (SHA-256 differs)")
        except OSError:
            bad.append(f"{f.file} (missing)")
    return bad


def verify(name: str, folder: Path | None = None) -> list[str]:
    """What is missing or altered in a data set's folder (default: the fetched one); empty: all there."""
    ds = dataset(name)
    return _check(folder or fetched_dir(name), ds)


def _offline_hint(ds: Dataset) -> str:
    return (f"without internet, download the files yourself ({', '.join('github.com/' + r for r in ds.repositories)}"
            f" at the commits in SOURCES.tsv) and set {ds.env} to their folder")


def fetch(name: str, *, base_url: str | None = None, force: bool = False,
          progress: Callable[[DataFile], None] | None = None) -> Path:
    """Fetch a data set into :func:`fetched_dir` (nothing to do if it is there and intact, unless ``force``);
    ``progress`` is called after each file. Raises :class:`DataError` in one line: the URL that failed and
    why, or the file whose SHA-256 does not match (nothing of the fetch is kept)."""
    import pooch
    import requests

    ds = dataset(name)
    target = fetched_dir(name)
    if not force and is_fetched(name) and not _check(target, ds):
        return target
    base = base_url or GITHUB_RAW
    pooch.get_logger().setLevel(logging.WARNING)  # pooch says "Downloading …" for every file; the bar says it
    home = data_home()
    try:
        home.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{name}-fetching-", dir=home))
    except OSError as exc:
        raise DataError(f"cannot write the data folder {home} ({exc.strerror or exc}); set {DATA_HOME_ENV} to another") from None
    try:
        downloader = pooch.HTTPDownloader(progressbar=False, timeout=TIMEOUT_S)
        for f in ds.files:
            url = f.url(base)
            where = staging / PurePosixPath(f.file).parent
            try:
                pooch.retrieve(url, known_hash=f"sha256:{f.sha256}", fname=PurePosixPath(f.file).name, path=where,
                               downloader=downloader, progressbar=False)
            except ValueError as exc:  # pooch: the SHA-256 does not match (the file is not kept)
                if "hash" not in str(exc).lower():
                    raise
                raise DataError(f"{url}: its SHA-256 is not the pinned {f.sha256[:12]}… (a changed or damaged "
                                f"file); nothing of {name} was kept") from None
            except requests.exceptions.RequestException as exc:
                raise DataError(f"cannot fetch {url} ({_reason(exc)}); {_offline_hint(ds)}") from None
            if progress is not None:
                progress(f)
        (staging / "README.md").write_text(ds.manifest_text(), encoding="utf-8")
        (staging / "SOURCES.tsv").write_text(_package_text(ds.sources), encoding="utf-8")
        if target.exists():
            shutil.rmtree(target)
        staging.rename(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def _reason(exc: Exception) -> str:
    """A request's failure in a few words (the HTTP status, or the connection's error without its repr)."""
    import requests

    if isinstance(exc, requests.exceptions.HTTPError) and exc.response is not None:
        return f"HTTP {exc.response.status_code} {exc.response.reason}"
    if isinstance(exc, requests.exceptions.Timeout):
        return f"no answer in {TIMEOUT_S:.0f} s"
    if isinstance(exc, requests.exceptions.ConnectionError):
        return "cannot connect: offline, or the host is unreachable"
    return type(exc).__name__
