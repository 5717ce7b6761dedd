"""Causal models written by an LLM: prompt, constrained answer, lenient parse, metrics.

The LLM gets the object's parts, part functions and (troubleshooting) the problem, in the style
of the planning prompts (:mod:`causalplan.llm.prompts`), and is asked for the causal model:

- assembly — which pairs of parts connect: ``{"reasoning": ..., "connections": [[a, b], ...]}``;
- troubleshooting — which parts and connections could cause the problem, most likely first:
  ``{"reasoning": ..., "causes": [[a], [a, b], ...]}``.

Where the backend can constrain decoding, the answer's schema lists the object's pairs (and, for
troubleshooting, its parts) as an enum, like :func:`causalplan.llm.parsing.answer_schema`. The
answer is parsed leniently (JSON in prose or code fences, ``"A-B"`` / ``"A, B"`` strings, names in
any case or by alias, or the authors' ``a,b|c,d`` line) into a set of attributes. An entry naming
a part the object does not have is dropped and its name counted as **hallucinated**; an entry
that is not one part or two different parts (one part in assembly) is dropped as **invalid**;
nothing is guessed.

With K samples (sample k: ``sample_index`` k and a seed derived from ``seed`` and k, so the
response cache makes a rerun free), the **aggregate** model marks the attributes named by at
least half of the K samples (2·count ≥ K; a sample that could not be parsed counts as naming
nothing), ranked by count, then by mean rank.

Metrics against the reference (the expert model), over attribute sets M (elicited) and E
(expert): precision = |M∩E| / |M|, recall = |M∩E| / |E|, F1 = 2PR / (P + R), Jaccard =
|M∩E| / |M∪E| (0 where a denominator is 0; Jaccard of two empty sets is 1).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import stat
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from causalplan._yaml import exists_message, write_text_atomic
from causalplan.errors import ConfigError
from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.basu2025 import format_line, write_causal_models
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel

from .backends.base import DEFAULT_TEMPERATURE, GenerationSettings, LLMBackend, LLMRequest, Message, as_backend
from .generation import check_generation_settings
from .parsing import REASONING_MAX_CHARS, find_part_loosely, json_candidates
from .prompts import part_functions_json

# ----- the prompt ----------------------------------------------------------------------------
_ASSEMBLY = """\
[Task Description]: You are helping the user understand how a {obj} is put together. The user will provide the \
list of parts in the object, the functions of each part and the function of the object as a whole.

Your task is to write down the causal model of the object: which pairs of parts connect to each other in the \
assembled object. Think about how each part's function depends on the other parts.

[Output rules and instructions:]

1. Consider the parts and their functions and think step by step about how the object works.
2. Explain your reasoning briefly.
3. List every pair of parts that connect, each pair once. The order of the two parts does not matter.
4. Only include parts provided by the user in the [Parts] list.
5. Answer with a single JSON object and nothing else, in this format:
{{"reasoning": "<your reasoning>", "connections": [["<part a>", "<part b>"], ...]}}"""

_TROUBLESHOOTING = """\
[Task Description]: You are helping the user troubleshoot a {obj}. The user will provide the list of parts in \
the object, the functions of each part and the function of the object as a whole, and the problem observed.

Your task is to write down the causal model of the problem: which parts, and which connections between two \
parts, could cause the problem. List the most likely cause first.

[Output rules and instructions:]

1. Consider the parts, their functions and the problem and think step by step about what could cause it.
2. Explain your reasoning briefly.
3. List the possible causes, most likely first, each once: a part as ["<part>"], a connection between two \
parts as ["<part a>", "<part b>"].
4. Only include parts provided by the user in the [Parts] list.
5. Answer with a single JSON object and nothing else, in this format:
{{"reasoning": "<your reasoning>", "causes": [["<part>"], ["<part a>", "<part b>"], ...]}}"""

#: The answer's list key per task.
ANSWER_KEY = {Task.ASSEMBLY: "connections", Task.TROUBLESHOOTING: "causes"}
_LIST_KEYS = ("connections", "causes", "edges", "pairs", "links", "causal_model", "model", "attributes", "faults")


def elicitation_messages(obj: ObjectModel, task: Task | str) -> tuple[Message, ...]:
    """The two chat messages: the static instructions, then Parts, Part functions and (troubleshooting) Problem."""
    task = Task(task)
    system = (_ASSEMBLY if task is Task.ASSEMBLY else _TROUBLESHOOTING).format(obj=obj.display_name)
    lines = [f"Parts: {', '.join(obj.parts)}", f"Part functions: {part_functions_json(obj)}"]
    if task is Task.TROUBLESHOOTING:
        lines.append(f"Problem: {obj.problem}")
    return (Message(role="system", content=system), Message(role="user", content="\n".join(lines)))


def elicitation_schema(
    obj: ObjectModel, task: Task | str, reasoning_max_chars: int | None = REASONING_MAX_CHARS
) -> dict[str, Any]:
    """JSON schema of the answer: the list's items are the object's attributes (pairs in part
    order; troubleshooting also single parts) as an enum, at most one item per attribute."""
    task = Task(task)
    attrs = obj.attributes(task)
    reasoning: dict[str, Any] = {"type": "string"}
    if reasoning_max_chars is not None:
        reasoning["maxLength"] = reasoning_max_chars
    items = {"enum": [list(a.parts) for a in attrs]}
    key = ANSWER_KEY[task]
    return {
        "type": "object",
        "properties": {"reasoning": reasoning, key: {"type": "array", "items": items, "maxItems": len(attrs)}},
        "required": ["reasoning", key],
    }


# ----- parsing -------------------------------------------------------------------------------
class ElicitStatus(StrEnum):
    """What parsing made of one answer."""

    OK = "ok"  # at least one attribute, nothing dropped
    PARTIAL = "partial"  # at least one attribute, some entries dropped (hallucinated or invalid)
    EMPTY = "empty"  # a list was found, but no attribute in it
    UNPARSEABLE = "unparseable"  # no list of parts found


@dataclass(frozen=True)
class ParsedModel:
    """One answer parsed: the attributes in the order named (most likely first), and what was dropped."""

    attributes: tuple[Attribute, ...]
    status: ElicitStatus
    hallucinated: tuple[str, ...] = ()  # unknown part names, one per occurrence
    invalid: tuple[str, ...] = ()  # entries that are not one part or two different parts
    reasoning: str | None = None

    @property
    def attribute_set(self) -> frozenset[Attribute]:
        return frozenset(self.attributes)


def _find_part(obj: ObjectModel, name: str) -> str | None:
    return find_part_loosely(obj, name.strip().strip("'\"`[]() ").strip())


_CALL = re.compile(r"^\s*[A-Za-z_]{2,40}\s*\((.*)\)\s*$")


_SEPARATORS = re.compile(r"\s*(?:,|;|–|—|\+|\||<->|->|\band\b|&)\s*")


def _names(obj: ObjectModel, entry: Any) -> list[str] | None:
    """The part names of one list entry, or None if the entry is not a part or a pair of names."""
    if isinstance(entry, dict):
        fields = {str(k).strip().lower(): v for k, v in entry.items()}
        for key in ("parts", "pair", "edge", "connection", "cause", "part"):
            if key in fields:
                return _names(obj, fields[key])
        values = [v for v in entry.values() if isinstance(v, str)]
        return values if 1 <= len(values) <= 2 else None
    if isinstance(entry, str):
        text = entry.strip()
        if m := _CALL.match(text):  # Connect(a, b) / Replace(a)
            text = m.group(1)
        parts = [p for p in _SEPARATORS.split(text) if p.strip()]
        if len(parts) == 1 and "-" in text and _find_part(obj, text) is None:  # Cord-Lightbulb, the label form
            parts = [p for p in text.split("-") if p.strip()]
        return parts
    if isinstance(entry, list | tuple) and all(isinstance(p, str) for p in entry):
        return list(entry)
    return None


def _entries(obj: ObjectModel, task: Task, items: Sequence[Any], reasoning: str | None) -> ParsedModel:
    attrs: list[Attribute] = []
    hallucinated: list[str] = []
    invalid: list[str] = []
    for entry in items:
        names = _names(obj, entry)
        shown = json.dumps(entry, ensure_ascii=False)[:80] if not isinstance(entry, str) else entry[:80]
        if names is None or not 1 <= len(names) <= 2:
            invalid.append(shown)
            continue
        parts = [_find_part(obj, n) for n in names]
        unknown = [n.strip() for n, p in zip(names, parts, strict=True) if p is None]
        if unknown:
            hallucinated.extend(unknown)
            continue
        resolved = list(dict.fromkeys(p for p in parts if p is not None))
        if task is Task.ASSEMBLY and len(resolved) != 2:
            invalid.append(shown)
            continue
        attr = obj.attribute(*resolved)
        if attr not in attrs:
            attrs.append(attr)
    dropped = bool(hallucinated or invalid)
    status = ElicitStatus.EMPTY if not attrs else ElicitStatus.PARTIAL if dropped else ElicitStatus.OK
    return ParsedModel(tuple(attrs), status, tuple(hallucinated), tuple(invalid), reasoning)


def _find_list(value: Any) -> tuple[list[Any], str | None] | None:
    if isinstance(value, list):
        return value, None
    if not isinstance(value, dict):
        return None
    lowered = {str(k).strip().lower().replace(" ", "_"): v for k, v in value.items()}
    reasoning = lowered.get("reasoning")
    reasoning = reasoning if isinstance(reasoning, str) else None
    for key in _LIST_KEYS:
        if isinstance(lowered.get(key), list):
            return lowered[key], reasoning
    return None


_EDGE = r"\s*[A-Za-z][\w\-]*\s*,\s*[A-Za-z][\w\-]*\s*"
_LINE = re.compile(rf"{_EDGE}(\|{_EDGE})*")


def parse_elicited(text: str, obj: ObjectModel, task: Task | str) -> ParsedModel:
    """The causal model an answer names (see the module docstring). Never raises."""
    task = Task(task)
    try:
        text = str(text)
        for value in json_candidates(text[:50_000]):
            found = _find_list(value)
            if found is not None:
                return _entries(obj, task, found[0], found[1])
        stripped = text.strip()
        if _LINE.fullmatch(stripped):  # the authors' line format, a,b|c,d
            return _entries(obj, task, [e.split(",") for e in stripped.split("|")], None)
    except Exception:  # the contract: garbage in, typed result out
        pass
    return ParsedModel((), ElicitStatus.UNPARSEABLE)


# ----- metrics and aggregate -----------------------------------------------------------------
@dataclass(frozen=True)
class EdgeMetrics:
    """Edge precision, recall, F1 and Jaccard of a model against a reference (module docstring)."""

    precision: float
    recall: float
    f1: float
    jaccard: float
    true_positives: int
    model_size: int
    reference_size: int

    def as_dict(self) -> dict[str, float | int]:
        return {
            "precision": self.precision, "recall": self.recall, "f1": self.f1, "jaccard": self.jaccard,
            "true_positives": self.true_positives, "model_size": self.model_size, "reference_size": self.reference_size,
        }


def edge_metrics(model: frozenset[Attribute] | CausalModel, reference: frozenset[Attribute] | CausalModel) -> EdgeMetrics:
    m = model.attributes if isinstance(model, CausalModel) else frozenset(model)
    e = reference.attributes if isinstance(reference, CausalModel) else frozenset(reference)
    tp = len(m & e)
    precision = tp / len(m) if m else 0.0
    recall = tp / len(e) if e else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    union = len(m | e)
    jaccard = tp / union if union else 1.0
    return EdgeMetrics(precision, recall, f1, jaccard, tp, len(m), len(e))


def aggregate_attributes(parsed: Sequence[ParsedModel]) -> tuple[Attribute, ...]:
    """Attributes named by at least half of the samples (2·count ≥ K), by count, then mean rank."""
    k = len(parsed)
    counts: Counter[Attribute] = Counter()
    ranks: dict[Attribute, list[int]] = {}
    for p in parsed:
        for r, a in enumerate(p.attributes):
            counts[a] += 1
            ranks.setdefault(a, []).append(r)
    kept = [a for a, c in counts.items() if 2 * c >= k]
    return tuple(sorted(kept, key=lambda a: (-counts[a], sum(ranks[a]) / len(ranks[a]), a)))


# ----- eliciting -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Elicitation:
    """What one elicitation asked and got: per sample the raw answer, the parsed and the model, and the metrics.

    ``models[k]`` is named ``llm:{llm}#{k + 1}``; ``aggregate`` (K > 1) is ``llm:{llm}``. ``reference``
    is the model the metrics compare with (the expert model).
    """

    object: str
    task: Task
    llm: str
    seed: int
    messages: tuple[Message, ...]
    raw: tuple[str, ...]
    parsed: tuple[ParsedModel, ...]
    models: tuple[CausalModel, ...]
    metrics: tuple[EdgeMetrics, ...]
    reference: CausalModel
    aggregate: CausalModel | None = None
    aggregate_metrics: EdgeMetrics | None = None
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def model(self) -> CausalModel:
        """The model to plan with: the aggregate with K > 1 samples, else the one sample."""
        return self.aggregate if self.aggregate is not None else self.models[0]

    @property
    def hallucinated(self) -> int:
        return sum(len(p.hallucinated) for p in self.parsed)

    def record(self, obj: ObjectModel) -> dict[str, Any]:
        """A JSON-serializable record: prompts, raw answers, parsed lines, metrics (what a store keeps)."""
        return {
            "object": self.object,
            "task": str(self.task),
            "llm": self.llm,
            "seed": self.seed,
            "settings": self.settings,
            "messages": [m.model_dump() for m in self.messages],
            "samples": [
                {
                    "id": m.name, "raw": raw, "status": str(p.status), "line": format_line(m, obj),
                    "ranked": [a.label for a in p.attributes], "hallucinated": list(p.hallucinated),
                    "invalid": list(p.invalid), "digest": m.digest(), "metrics": mt.as_dict(),
                }
                for m, raw, p, mt in zip(self.models, self.raw, self.parsed, self.metrics, strict=True)
            ],
            "aggregate": None if self.aggregate is None or self.aggregate_metrics is None else {
                "id": self.aggregate.name, "line": format_line(self.aggregate, obj), "digest": self.aggregate.digest(),
                "metrics": self.aggregate_metrics.as_dict(),
            },
            "reference": {"id": self.reference.name, "line": format_line(self.reference, obj)},
        }


def check_settings(owner: str = "elicit", **settings: Any) -> None:
    """Check generation settings (``temperature``, ``max_tokens``, ``constrained``) against their one
    declaration (:class:`~causalplan.llm.generation.GenerationOptions`, which the LLM planners' options
    include): a bad value is one :class:`ConfigError` line, as for ``causalplan run``."""
    check_generation_settings(owner, **settings)


def _sample_seed(seed: int, k: int) -> int:
    return int.from_bytes(hashlib.sha256(f"elicit:{seed}:{k}".encode()).digest()[:4], "big") % (2**31 - 1)


def elicit_causal_model(
    obj: ObjectModel,
    task: Task | str,
    backend: LLMBackend,
    samples: int = 1,
    seed: int = 0,
    *,
    llm: str | None = None,
    constrained: bool | None = None,
    temperature: float | None = DEFAULT_TEMPERATURE,
    max_tokens: int | None = None,
    reference: CausalModel | None = None,
) -> Elicitation:
    """Ask ``backend`` ``samples`` times for the causal model of ``obj`` for ``task``.

    ``constrained`` None = the backend's default (``capabilities.constrained``); ``max_tokens`` None =
    enough for the longest allowed answer. Sample k is request ``sample_index`` k and ``step`` k
    (a scripted backend answers sample k with its k-th answer).
    """
    task = Task(task)
    if samples < 1:
        raise ConfigError(f"samples must be ≥ 1, got {samples}")
    check_settings(temperature=temperature, max_tokens=max_tokens, constrained=constrained)
    backend = as_backend(backend)
    name = llm or backend.model or backend.name
    use_schema = backend.capabilities.constrained if constrained is None else constrained
    schema = elicitation_schema(obj, task) if use_schema else None
    budget = max_tokens or 96 + 14 * len(obj.attributes(task))
    messages = elicitation_messages(obj, task)
    reference = reference or obj.causal_model(task, EXPERT)
    raw: list[str] = []
    parsed: list[ParsedModel] = []
    models: list[CausalModel] = []
    for k in range(samples):
        settings = GenerationSettings(
            temperature=temperature, max_tokens=budget, response_schema=schema, seed=_sample_seed(seed, k)
        )
        response = backend.generate(LLMRequest(messages=messages, settings=settings, sample_index=k, step=k))
        p = parse_elicited(response.text, obj, task)
        raw.append(response.text)
        parsed.append(p)
        models.append(
            CausalModel(
                name=f"llm:{name}#{k + 1}", task=task, attributes=p.attribute_set,
                source=f"elicited from {name}, seed {seed}, sample {k + 1}",
            )
        )
    aggregate = aggregate_metrics = None
    if samples > 1:
        attrs = aggregate_attributes(parsed)
        aggregate = CausalModel(
            name=f"llm:{name}", task=task, attributes=frozenset(attrs),
            source=f"elicited from {name}, seed {seed}: attributes named by at least half of {samples} samples",
        )
        aggregate_metrics = edge_metrics(aggregate, reference)
    return Elicitation(
        object=obj.name,
        task=task,
        llm=name,
        seed=seed,
        messages=messages,
        raw=tuple(raw),
        parsed=tuple(parsed),
        models=tuple(models),
        metrics=tuple(edge_metrics(m, reference) for m in models),
        reference=reference,
        aggregate=aggregate,
        aggregate_metrics=aggregate_metrics,
        settings={"constrained": use_schema, "temperature": temperature, "max_tokens": budget, "samples": samples},
    )


def elicit_with_spec(
    obj: ObjectModel,
    task: Task | str,
    spec: str | LLMBackend,
    samples: int = 1,
    seed: int = 0,
    *,
    cache: bool | None = None,
    cache_path: str | Path | None = None,
    **options: Any,
) -> Elicitation:
    """:func:`elicit_causal_model` with a backend spec (``smollm2``, ``openai:MODEL``, ``scripted:FILE``…),
    through the standard stack (retries, the response cache — on except for scripted backends)."""
    from causalplan import llm as _llm  # the package's public names (the backend registry may move)

    # everything but the generation settings is the backend's, checked by its declaration (a bad name: one line)
    backend_opts = {k: options.pop(k) for k in list(options) if k not in ("temperature", "max_tokens", "constrained")}
    # checked before the backend is resolved: a bad value loads no model
    check_settings(**{k: v for k, v in options.items() if k in ("temperature", "max_tokens", "constrained")})
    resolved = _llm.resolve_spec(spec, **backend_opts)
    raw = resolved.backend
    use_cache = (raw.name != "scripted") if cache is None else cache
    backend = _llm.wrap_backend(raw, cache=use_cache, cache_path=cache_path, key_options=resolved.cache_options(),
                                key_plugin=resolved.cache_plugin())
    label = spec if isinstance(spec, str) else None
    return elicit_causal_model(obj, task, backend, samples, seed, llm=label, **options)


def elicited_model(obj: ObjectModel, task: Task | str, spec: str, seed: int = 0) -> CausalModel:
    """The HCM of the causal-model value ``llm:SPEC``: one cached sample from ``spec`` at ``seed``, named ``llm:SPEC``
    — the ``elicit`` a caller above the LLM layer hands to :func:`causalplan.objects.sources.resolve_causal_models`.
    (A grid keeps it in its results store: :mod:`causalplan.experiments.elicitations`.)"""
    return grid_model(elicit_with_spec(obj, task, spec, samples=1, seed=seed), spec)


def grid_model(elicitation: Elicitation, spec: str) -> CausalModel:
    """The model ``llm:SPEC`` plans with: the elicitation's (the aggregate with K > 1 samples), named ``llm:SPEC``."""
    m = elicitation.model
    return CausalModel(name=f"llm:{spec}", task=m.task, attributes=m.attributes, source=m.source)


def elicitation_paths(path: str | Path, samples: int) -> list[Path]:
    """The files :func:`write_elicitation` writes for ``samples`` samples: ``path``, the aggregate
    ``<stem>.aggregate<suffix>`` (K > 1) and the record ``<stem>.elicit.json``."""
    path = Path(path)
    return [path, *([aggregate_path(path)] if samples > 1 else []), record_path(path)]


def check_outputs(paths: Sequence[Path], *, overwrite: bool = False, inputs: Sequence[str | Path] = ()) -> None:
    """Refuse, before anything is asked or written, an output that is not a regular file, that exists
    (unless ``overwrite``), or that is one of the command's ``inputs`` (the object file, the scripted
    answers…: never, even with ``overwrite``). One :class:`ConfigError` line naming the file."""
    for p in paths:
        try:
            st = p.stat()
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise ConfigError(f"{p}: cannot write the file ({exc.strerror or exc})") from None
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{p}: not a regular file (a folder, device or pipe); give another --out")
        for source in inputs:
            with contextlib.suppress(OSError):
                if os.path.samefile(p, source):
                    raise ConfigError(f"{p}: it is an input of this command ({source}); give another --out")
        if not overwrite:
            raise ConfigError(exists_message(p))


def write_elicitation(
    path: str | Path, elicitation: Elicitation, obj: ObjectModel, *, overwrite: bool = False
) -> list[Path]:
    """Write the samples to ``path`` (one line each, the authors' format; an empty model is a blank line),
    the aggregate (K > 1) to ``<stem>.aggregate<suffix>``, and the record to ``<stem>.elicit.json``.

    An existing file is refused (:class:`ConfigError`, nothing written) unless ``overwrite``; each
    file is written atomically (a temporary file renamed into place: never half a file)."""
    path = Path(path)
    check_outputs([path, *([aggregate_path(path)] if elicitation.aggregate is not None else []), record_path(path)],
                  overwrite=overwrite)
    try:
        record_text = json.dumps(elicitation.record(obj), indent=1, ensure_ascii=False, allow_nan=False) + "\n"
    except ValueError as exc:  # NaN or infinity in a setting: not JSON
        raise ConfigError(f"{record_path(path)}: the record is not valid JSON ({exc}); check the settings") from None
    written = [write_causal_models(path, list(elicitation.models), obj, overwrite=overwrite)]
    if elicitation.aggregate is not None:
        written.append(write_causal_models(aggregate_path(path), [elicitation.aggregate], obj, overwrite=overwrite))
    written.append(write_text_atomic(record_path(path), record_text, overwrite=overwrite, error=ConfigError))
    return written


def record_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}.elicit.json")


def aggregate_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}.aggregate{path.suffix or '.txt'}")
