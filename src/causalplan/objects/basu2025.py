"""The causal-model files published by Basu et al. (2025): the line format, the data folder, the manifest.

**Line format.** One causal model per line; edges ``a,b`` separated by ``|``; ``a,a`` marks the
part ``a`` itself. Names are the short ids (``lampbody``), resolved through the object's aliases.
A blank line is a participant with an *empty* model (no attribute marked: prior 1 − α
everywhere), as the authors' code counts it (their reader pushes one, empty, model per line;
flashlight assembly line 84). A line that names an unknown part, or is otherwise malformed,
is reported with its file and line and, by ``on_bad_model``, rejected (``error``, the default)
or skipped (``skip``, logged as a warning) — never silently changed.

**Data folder.** The authors' files are not part of the package (their repositories carry no
licence); ``causalplan data get basu2025`` fetches them (:mod:`causalplan.objects.datasets`). They are read
from a folder: the ``data_dir`` argument, else ``$CAUSALPLAN_BASU2025_DIR``, else the folder the fetch put
them in, else ``../shared/basu2025`` beside the checkout or beside the working directory. Its
``README.md`` manifest (a table ``| file | object | task | kind | models |``) maps each file to
its object, task and kind; ``{Wall,Desk,Flash,Kero}`` in a file name expands in order to the
objects of the row (``the four lamps``), ``{…}`` repeats the previous row's alternatives.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePosixPath

from causalplan._yaml import read_text_file, read_text_line, write_text_atomic
from causalplan.errors import ConfigError, ObjectFileError, check_choice
from causalplan.limits import MAX_MODELS_FILE_BYTES, MAX_MODELS_FILE_LINES, short_list
from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.datasets import fetched_dir
from causalplan.objects.object_model import ObjectModel
from causalplan.options import show

log = logging.getLogger("causalplan.objects")

#: What to do with a malformed line: reject it (raise) or skip it (with a warning).
BAD_MODEL_POLICIES = ("error", "skip")
DEFAULT_ON_BAD_MODEL = "error"

#: The environment variable naming the folder of the authors' files.
DATA_DIR_ENV = "CAUSALPLAN_BASU2025_DIR"

#: The kinds of published model (manifest column "kind").
KINDS = ("expert", "crowd", "aggregate", "ensemble", "chatgpt")

#: Where the files come from (printed when the folder is missing).
SOURCE = (
    "the public repositories of Basu et al. (2025), github.com/Semanti1/object_assembly_stable_version "
    "and github.com/Semanti1/troubleshooting_stable_one_error"
)

#: Object groups the manifest names in its object column.
_GROUPS = {"the four lamps": ("wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp")}


# ----- the line format ---------------------------------------------------------------------
def parse_line(line: str, obj: ObjectModel, task: Task, where: str) -> frozenset[Attribute]:
    """The attributes of one ``a,b|c,d|e,e`` line (a blank line: none)."""
    attrs: set[Attribute] = set()
    for k, edge in enumerate(e for e in line.strip().split("|") if e.strip()):
        names = [n.strip() for n in edge.split(",")]
        if len(names) != 2 or not all(names):
            raise ObjectFileError(f"{where}: edge {k + 1} {show(edge)} is not of the form a,b")
        parts = []
        for n in names:
            part = obj.find_part(n)
            if part is None:
                raise ObjectFileError(
                    f"{where}: edge {k + 1} {show(edge)}: {show(n)} is not a part of {obj.name} "
                    f"({short_list(obj.parts)})"
                )
            parts.append(part)
        attr = obj.attribute(*parts)
        if task is Task.ASSEMBLY and not attr.is_pair:
            raise ObjectFileError(f"{where}: edge {k + 1} {show(edge)} marks a part; assembly models link pairs")
        attrs.add(attr)
    return frozenset(attrs)


def format_line(model: CausalModel | frozenset[Attribute], obj: ObjectModel) -> str:
    """A model in the authors' line format, with canonical part names, in attribute order (``a,a`` = part a)."""
    attrs = model.attributes if isinstance(model, CausalModel) else model
    order = {a: i for i, a in enumerate(obj.attributes(Task.TROUBLESHOOTING))}
    edges = sorted(attrs, key=lambda a: order.get(a, len(order)))
    return "|".join(",".join(a.parts if a.is_pair else a.parts * 2) for a in edges)


def _read_text(path: Path) -> list[str]:
    """The lines of a whole file of models: at most :data:`~causalplan.limits.MAX_MODELS_FILE_BYTES` and
    :data:`~causalplan.limits.MAX_MODELS_FILE_LINES` (a blank line is a model too)."""
    lines = read_text_file(path, ObjectFileError, max_bytes=MAX_MODELS_FILE_BYTES, encoding="utf-8-sig").splitlines()
    if len(lines) > MAX_MODELS_FILE_LINES:
        raise ObjectFileError(
            f"{path}: {len(lines):,} lines, more than the {MAX_MODELS_FILE_LINES:,} models a causal-model file may hold "
            "(one model a line; a blank line is the empty model)"
        )
    return lines


def _model(line: str, i: int, path: Path, base: str, obj: ObjectModel, task: Task) -> CausalModel:
    attrs = parse_line(line, obj, task, f"{path}:{i}")
    note = "" if line.strip() else " (blank line: empty model)"
    return CausalModel(name=f"{base}:{i}", task=task, attributes=attrs, source=f"{path}:{i}{note}")


def read_causal_models(
    path: str | Path,
    obj: ObjectModel,
    task: Task | str,
    name: str | None = None,
    *,
    on_bad_model: str = DEFAULT_ON_BAD_MODEL,
) -> list[CausalModel]:
    """Every model in a basu2025-format file, one per line, named ``{name}:{line}`` (name defaults to the file stem).

    A blank line gives an empty model. A malformed line raises :class:`ObjectFileError` naming
    file, line and edge (``on_bad_model="error"``) or is skipped with a warning (``"skip"``).
    """
    check_choice("on_bad_model", on_bad_model, BAD_MODEL_POLICIES)
    path, task = Path(path), Task(task)
    base = name or path.stem
    lines = _read_text(path)
    if not lines:
        raise ObjectFileError(f"{path}: no causal model in the file (expected one a,b|c,d line per model)")
    models = []
    for i, line in enumerate(lines, start=1):
        try:
            models.append(_model(line, i, path, base, obj, task))
        except ObjectFileError as exc:
            if on_bad_model == "error":
                raise
            log.warning("%s (skipped: on_bad_model=skip)", exc)
    return models


def read_causal_model(
    path: str | Path, obj: ObjectModel, task: Task | str, line: int, name: str | None = None
) -> CausalModel:
    """The model on one line (counted from 1) of a basu2025-format file; other lines are not parsed, and the
    file is read only up to that line (:func:`~causalplan._yaml.read_text_line`)."""
    path, task = Path(path), Task(task)
    if not 1 <= line <= MAX_MODELS_FILE_LINES:
        raise ConfigError(f"{path}: no line {line}; a causal-model file has at most {MAX_MODELS_FILE_LINES:,} lines")
    text, count = read_text_line(path, ObjectFileError, line, max_bytes=MAX_MODELS_FILE_BYTES, encoding="utf-8-sig")
    if text is None:
        raise ConfigError(f"{path}: no line {line}; the file has {count} line{'s' * (count != 1)}")
    return _model(text, line, path, name or path.stem, obj, task)


def write_causal_models(
    path: str | Path, models: list[CausalModel], obj: ObjectModel, *, overwrite: bool = True
) -> Path:
    """Write models in the line format, one per line (an empty model is a blank line), atomically
    (:func:`write_text_atomic`; ``overwrite`` False refuses an existing file)."""
    text = "".join(format_line(m, obj) + "\n" for m in models)
    return write_text_atomic(path, text, overwrite=overwrite, error=ObjectFileError)


# ----- the data folder and its manifest -------------------------------------------------------
def _default_dirs() -> list[Path]:
    """Where the files are looked for without an argument or $CAUSALPLAN_BASU2025_DIR: the folder
    ``causalplan data get basu2025`` fetches into, then ``../shared/basu2025`` beside the checkout or beside
    the working directory."""
    repo = Path(__file__).resolve().parents[3]  # src/causalplan/objects/basu2025.py -> the checkout
    return [fetched_dir("basu2025"), (repo.parent / "shared" / "basu2025").resolve(),
            (Path.cwd().parent / "shared" / "basu2025").resolve()]


def data_dir(path: str | Path | None = None) -> Path:
    """The folder of the authors' files: ``path``, else ``$CAUSALPLAN_BASU2025_DIR``, else the folder
    ``causalplan data get basu2025`` fetched, else ``../shared/basu2025``."""
    if path is not None or os.environ.get(DATA_DIR_ENV):
        chosen = Path(path if path is not None else os.environ[DATA_DIR_ENV]).expanduser()
        origin = "the data folder" if path is not None else f"${DATA_DIR_ENV}"
        if not (chosen / "README.md").is_file():
            raise ConfigError(
                f"{origin} {chosen} holds no basu2025 manifest (README.md); the published causal models come "
                f"from {SOURCE}: run `causalplan data get basu2025`, or put their files and manifest there, or "
                f"set {DATA_DIR_ENV} / --data-dir"
            )
        return chosen
    candidates = list(dict.fromkeys(_default_dirs()))
    for candidate in candidates:
        if (candidate / "README.md").is_file():
            return candidate
    raise ConfigError(
        f"the published causal models of Basu et al. (2025) are not here (looked in "
        f"{', '.join(map(str, candidates))}): run `causalplan data get basu2025` (it fetches them from {SOURCE} "
        f"at pinned commits), or put them with their manifest README.md in a folder and set {DATA_DIR_ENV} "
        f"(or --data-dir)"
    )


@dataclass(frozen=True)
class Basu2025File:
    """One file of the authors' data, as the manifest describes it.

    ``models`` is the manifest's count of (non-empty) models; ``variant`` tells apart two files
    of the same object, task and kind (the sink's two expert models).
    """

    path: str  # relative to the data folder
    object: str
    task: Task
    kind: str  # one of KINDS
    models: int
    variant: str = ""


def _kind(text: str) -> tuple[str, str]:
    low = text.lower()
    for kind in ("chatgpt", "ensemble", "aggregate", "crowd", "expert"):
        if kind in low:
            variant = re.search(r"variant\s*(\w+)", low)
            return kind, variant.group(1) if variant else ""
    raise ValueError(f"unknown kind {show(text)}; the kinds are {', '.join(KINDS)}")


def _expand(pattern: str, previous: list[str]) -> tuple[list[str], list[str]]:
    """The file names of a pattern with at most one ``{a,b,…}`` (``{…}``: the previous alternatives)."""
    m = re.search(r"\{([^}]*)\}", pattern)
    if not m:
        return [pattern], previous
    inner = m.group(1).strip()
    alternatives = previous if inner in ("…", "...") else [a.strip() for a in inner.split(",")]
    if not alternatives:
        raise ValueError(f"{show(pattern)}: '{{…}}' with no earlier alternatives to repeat")
    return [pattern[: m.start()] + a + pattern[m.end() :] for a in alternatives], alternatives


def parse_manifest(text: str, where: str = "README.md") -> tuple[Basu2025File, ...]:
    """The files of a manifest table ``| file | object | task | kind | models |``."""
    rows: list[Basu2025File] = []
    previous: list[str] = []
    for n, line in enumerate(text.splitlines(), start=1):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.lstrip().startswith("|") or len(cells) != 5 or cells[0] in ("file", "") or set(cells[0]) <= {"-"}:
            continue
        pattern, objects, task, kind_text, count = cells
        try:
            paths, previous = _expand(pattern, previous)
            for p in paths:
                parts = PurePosixPath(p.replace("\\", "/")).parts
                if not p or p.startswith(("/", "\\")) or re.match(r"[A-Za-z]:", p) or ".." in parts:
                    raise ValueError(f"file {show(p)}: give a path inside the data folder (relative, without '..')")
            if task not in {t.value for t in Task}:
                raise ValueError(f"task {show(task)}: use {' or '.join(t.value for t in Task)}")
            names = _GROUPS.get(objects.lower(), (objects,))
            if len(names) != len(paths):
                raise ValueError(f"{len(paths)} files for {len(names)} objects ({show(objects)})")
            kind, variant = _kind(kind_text)
            m = re.match(r"\s*(\d+)", count)
            if not m:
                raise ValueError(f"model count {show(count)} is not a number")
            rows.extend(Basu2025File(p, o, Task(task), kind, int(m.group(1)), variant) for p, o in zip(paths, names, strict=True))
        except ValueError as exc:
            raise ConfigError(f"{where}:{n}: cannot read the manifest row: {exc}") from None
    if not rows:
        raise ConfigError(f"{where}: no manifest table (| file | object | task | kind | models |)")
    return tuple(rows)


#: Bytes of the manifest README.md (the authors' is under 3 KB).
MAX_MANIFEST_BYTES = 1024 * 1024


@lru_cache(maxsize=8)
def _manifest(folder: Path) -> tuple[Basu2025File, ...]:
    readme = folder / "README.md"
    # a regular file of at most MAX_MANIFEST_BYTES, UTF-8 (a BOM is allowed, as in the data files)
    text = read_text_file(readme, ConfigError, max_bytes=MAX_MANIFEST_BYTES, encoding="utf-8-sig")
    return parse_manifest(text, str(readme))


def basu2025_files(folder: str | Path | None = None) -> tuple[Basu2025File, ...]:
    """Every file of the authors' data, with its object, task, kind and model count, from the manifest."""
    return _manifest(data_dir(folder))


def published(
    obj_name: str, task: Task | str, kind: str | None = None, folder: str | Path | None = None
) -> Iterator[Basu2025File]:
    """The manifest's files for an object and task (of one kind, or of every kind)."""
    task = Task(task)
    for entry in basu2025_files(folder):
        if entry.object == obj_name and entry.task is task and (kind is None or entry.kind == kind):
            yield entry
