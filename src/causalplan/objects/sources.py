"""Causal-model specs: one string names the HCM (or the HCMs) a planner is given.

=================  ===========================================================================
``expert``         the object's expert model (the default; shipped in the object file)
``none``           the empty model: no attribute marked, prior 1 − α everywhere
``crowd``          every participant model published for the object and task, one per line
``crowd:N``        N participants drawn from ``seed`` (same seed, same participants)
``crowd#K``        participant K: line K of the published file
``aggregate``      the published aggregate of the participants (troubleshooting, the four lamps)
``ensemble``       the published classifier-ensemble model (troubleshooting, the four lamps)
``chatgpt``        the published ChatGPT-made model (the four lamps)
``llm:SPEC``       a model elicited from the LLM backend SPEC (the caller passes ``elicit``)
``FILE``           every line of a file in the authors' line format; ``FILE:LINE`` one line
``NAME``           a model attached to the object by name (e.g. ``sink_2``)
=================  ===========================================================================

Each model's ``name`` is its stable id — ``expert``, ``none``, ``crowd#37``, ``aggregate``,
``ensemble``, ``chatgpt``, ``llm:SPEC``, ``file:NAME:LINE`` (NAME the file's name), or the
attached name — and :meth:`CausalModel.digest` names its attribute set. The published kinds
are read from the authors' data folder (:func:`causalplan.objects.basu2025.data_dir`), never
from the package. The keywords win over a file of the same name (write ``./crowd``).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from causalplan.errors import ConfigError, did_you_mean
from causalplan.limits import short_list
from causalplan.objects.attribute import Task
from causalplan.objects.basu2025 import (
    DEFAULT_ON_BAD_MODEL,
    KINDS,
    basu2025_files,
    data_dir,
    published,
    read_causal_model,
    read_causal_models,
)
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel

NONE = "none"
CROWD = "crowd"
#: The published kinds a spec names directly (each read from the data folder).
PUBLISHED_KINDS = ("crowd", "aggregate", "ensemble", "chatgpt")
#: The forms a causal-model spec takes (for help texts and errors).
CAUSAL_MODEL_SPECS = (
    "expert", "none", "crowd", "crowd:N", "crowd#K", "aggregate", "ensemble", "chatgpt", "llm:SPEC", "FILE", "FILE:LINE", "NAME",
)

#: Elicits the model of ``llm:SPEC``: (object, task, SPEC, seed) → the model, named ``llm:SPEC``. The LLM
#: layer provides it (:func:`causalplan.llm.elicit.elicited_model`); objects never imports it.
Elicitor = Callable[[ObjectModel, Task, str, int], CausalModel]

_CROWD_N = re.compile(r"crowd:(\S+)")
_CROWD_K = re.compile(r"crowd#(\S+)")
_FILE_LINE = re.compile(r"(.+):(\d+)")


@dataclass(frozen=True)
class CausalModelSpec:
    """A parsed spec: ``kind`` is expert, none, crowd, aggregate, ensemble, chatgpt, llm, file or name.

    ``count`` is N of ``crowd:N``; ``line`` is K of ``crowd#K`` or LINE of ``FILE:LINE``;
    ``arg`` is the file path, the attached model's name or the LLM spec.
    """

    text: str
    kind: str
    arg: str = ""
    count: int | None = None
    line: int | None = None

    @property
    def single(self) -> bool:
        """Whether the spec names exactly one model whatever the object (``crowd``, ``crowd:N``, ``FILE`` may name many)."""
        return self.kind not in (CROWD, "file") or self.line is not None or self.count == 1


def _positive(text: str, what: str, spec: str) -> int:
    if not (text.isascii() and text.isdigit()) or len(text) > 18 or int(text) < 1:  # 18 digits: any line or count there is
        raise ConfigError(f"causal model {spec[:80]!r}: {what} must be a whole number ≥ 1, got {text[:24]!r}")
    return int(text)


def parse_causal_model_spec(spec: str) -> CausalModelSpec:
    """Parse a spec without an object (what a config can check before it runs). Files are not checked here."""
    text = str(spec).strip()
    if not text:
        raise ConfigError(f"empty causal model; use one of {', '.join(CAUSAL_MODEL_SPECS)}")
    low = text.lower()
    if low in (EXPERT, NONE, *PUBLISHED_KINDS):
        return CausalModelSpec(text, low)
    if m := _CROWD_N.fullmatch(low):
        return CausalModelSpec(text, CROWD, count=_positive(m.group(1), "N of crowd:N", text))
    if m := _CROWD_K.fullmatch(low):
        return CausalModelSpec(text, CROWD, line=_positive(m.group(1), "K of crowd#K", text))
    if low.startswith("llm:"):
        rest = text[4:].strip()
        if not rest:
            raise ConfigError(f"causal model {text!r}: name the LLM, e.g. llm:smollm2 or llm:openai:gpt-4o")
        return CausalModelSpec(text, "llm", arg=rest)
    if _is_file(text):
        return CausalModelSpec(text, "file", arg=text)
    if (m := _FILE_LINE.fullmatch(text)) and _is_file(m.group(1)):
        return CausalModelSpec(text, "file", arg=m.group(1), line=_positive(m.group(2), "LINE of FILE:LINE", text))
    return CausalModelSpec(text, "name", arg=text)


def _is_file(text: str) -> bool:
    """Whether ``text`` names a file (``~user`` expanded); an unknown user or a name too long is none."""
    try:
        return Path(text).expanduser().is_file()
    except (RuntimeError, OSError):
        return False


def looks_like_path(text: str) -> bool:
    """True when a causal-model name reads as a file path (a slash, or a file extension, maybe with :LINE)."""
    return "/" in text or "\\" in text or bool(re.search(r"\.\w{1,4}(:\d+)?$", text))


def sample_participants(count: int, n: int, seed: int) -> list[int]:
    """N of ``count`` participant numbers (1-based, ascending), drawn from ``seed``.

    Participants are ranked by SHA-256 of ``"{seed}:{k}"`` and the first N taken: stable across
    Python and numpy versions, and nested (the sample of N is inside the sample of N + 1).
    """
    if not 1 <= n <= count:
        raise ConfigError(f"crowd:{n}: there are {count} participants; draw 1 to {count}")
    ranked = sorted(range(1, count + 1), key=lambda k: hashlib.sha256(f"{seed}:{k}".encode()).digest())
    return sorted(ranked[:n])


def _published_file(obj: ObjectModel, task: Task, kind: str, folder: str | Path | None) -> Path:
    root = data_dir(folder)
    entries = list(published(obj.name, task, kind, root))
    if not entries:
        here = sorted({e.kind for e in published(obj.name, task, None, root)}, key=KINDS.index)
        objects = sorted({e.object for e in basu2025_files(root) if e.kind == kind and e.task is task})
        raise ConfigError(
            f"no {kind} causal model is published for {obj.name} {task}; the kinds published for it: "
            f"{', '.join(here) or 'none'}; {kind} {task} models exist for: {', '.join(objects) or 'no object'}"
        )
    return root / entries[0].path


def _renamed(models: list[CausalModel], names: list[str]) -> list[CausalModel]:
    return [CausalModel(n, m.task, m.attributes, m.source) for m, n in zip(models, names, strict=True)]


def resolve_causal_models(
    obj: ObjectModel,
    task: Task | str,
    spec: str,
    *,
    data_dir: str | Path | None = None,
    seed: int | None = None,
    on_bad_model: str = DEFAULT_ON_BAD_MODEL,
    elicit: Elicitor | None = None,
) -> list[CausalModel]:
    """The causal models a spec names for ``obj`` and ``task`` (see the module docstring), each named by its id.

    ``data_dir`` is the folder of the authors' files; ``seed`` draws ``crowd:N`` (and seeds an
    ``llm:SPEC`` elicitation); ``on_bad_model`` (``error`` | ``skip``) rules malformed lines of
    the files read whole (``crowd``, ``crowd:N``, ``FILE``); ``elicit`` makes the model of an
    ``llm:SPEC`` (:data:`Elicitor`; without it such a spec is refused). Every failure is a one-line
    :class:`~causalplan.errors.CausalplanError` saying what to give instead.
    """
    task = Task(task)
    folder = data_dir
    parsed = parse_causal_model_spec(spec)
    kind = parsed.kind
    if kind == EXPERT:
        return [obj.causal_model(task, EXPERT)]
    if kind == NONE:
        return [CausalModel(name=NONE, task=task, attributes=frozenset(), source="none: the empty model")]
    if kind == CROWD:
        path = _published_file(obj, task, CROWD, folder)
        if parsed.line is not None:
            (model,) = _renamed([read_causal_model(path, obj, task, parsed.line)], [f"crowd#{parsed.line}"])
            return [model]
        models = read_causal_models(path, obj, task, on_bad_model=on_bad_model)
        numbers = [int(m.name.rpartition(":")[2]) for m in models]
        models = _renamed(models, [f"crowd#{k}" for k in numbers])
        if parsed.count is None:
            return models
        if seed is None:
            raise ConfigError(f"causal model {spec!r}: crowd:N draws participants from a seed; give one (--seed)")
        chosen = set(sample_participants(len(models), parsed.count, seed))
        return [m for k, m in enumerate(models, start=1) if k in chosen]
    if kind in PUBLISHED_KINDS:
        path = _published_file(obj, task, kind, folder)
        models = read_causal_models(path, obj, task, on_bad_model=on_bad_model)
        return _renamed(models, [kind] if len(models) == 1 else [f"{kind}#{m.name.rpartition(':')[2]}" for m in models])
    if kind == "llm":
        if elicit is None:
            raise ConfigError(
                f"causal model {spec!r}: an llm: model is elicited by an LLM, which this caller does not provide "
                "(from Python: elicit=causalplan.llm.elicit.elicited_model)"
            )
        return [elicit(obj, task, parsed.arg, 0 if seed is None else seed)]
    if kind == "file":
        path = Path(parsed.arg).expanduser()
        base = f"file:{path.name}"
        if parsed.line is not None:
            return [read_causal_model(path, obj, task, parsed.line, name=base)]
        return read_causal_models(path, obj, task, name=base, on_bad_model=on_bad_model)
    attached = obj.causal_models.get(task, {})
    if parsed.arg in attached:
        return [attached[parsed.arg]]
    if looks_like_path(parsed.arg):
        raise ConfigError(f"causal model {spec!r}: no such file (a file path, or FILE:LINE with LINE ≥ 1)")
    raise ConfigError(
        f"{obj.name}: no {task} causal model named {spec!r}{did_you_mean(spec, [*CAUSAL_MODEL_SPECS, *attached])}; "
        f"use one of {', '.join(CAUSAL_MODEL_SPECS)}"
        f" (attached to {obj.name}: {short_list(attached) or 'none'})"
    )


def resolve_causal_model(
    obj: ObjectModel,
    task: Task | str,
    spec: str,
    *,
    data_dir: str | Path | None = None,
    seed: int | None = None,
    on_bad_model: str = DEFAULT_ON_BAD_MODEL,
    elicit: Elicitor | None = None,
) -> CausalModel:
    """The one model a spec names; a spec naming several (``crowd``, ``crowd:N``, a whole FILE) is an error."""
    models = resolve_causal_models(obj, task, spec, data_dir=data_dir, seed=seed, on_bad_model=on_bad_model,
                                   elicit=elicit)
    if len(models) != 1:
        raise ConfigError(
            f"causal model {spec!r} names {len(models)} models ({models[0].name} … {models[-1].name}); "
            f"name one (crowd#K, FILE:LINE) or run each in turn"
        )
    return models[0]
