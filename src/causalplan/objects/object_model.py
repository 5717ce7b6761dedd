"""An object with resolved part names: the domain model every task and planner reads."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from functools import cached_property

from causalplan.errors import ObjectFileError, UnknownPartError
from causalplan.limits import MAX_NAME_CHARS, MAX_PARTS, NameSet, check_name, name_key, short_list, shown_name
from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel

EXPERT = "expert"


@dataclass(frozen=True)
class ObjectModel:
    """An object of the catalogue or of a user's file.

    ``parts`` keeps the file's order; pairs are ordered by it, and so are attributes:
    first every pair (``itertools.combinations`` order), then, for troubleshooting,
    every part. This is the order of the belief in the paper's Fig. 8.
    """

    name: str
    display_name: str
    function: str
    parts: tuple[str, ...]
    part_functions: dict[str, str]
    aliases: dict[str, str]  # name_key of a name or alias (NFC, case-folded) -> canonical part name
    connections: frozenset[Attribute]
    problem: str
    faults: tuple[Attribute, ...]
    causal_models: dict[Task, dict[str, CausalModel]] = field(default_factory=dict)
    source: str = ""

    # ----- parts and attributes -------------------------------------------------
    @property
    def n_parts(self) -> int:
        return len(self.parts)

    @property
    def n_pairs(self) -> int:
        """P = n(n-1)/2."""
        n = self.n_parts
        return n * (n - 1) // 2

    def resolve_part(self, name: str, where: str = "") -> str:
        """Canonical name of a part given by name or alias, in any case."""
        key = name_key(name)
        try:
            return self.aliases[key]
        except KeyError:
            at = f" ({where})" if where else ""
            raise UnknownPartError(
                f"{self.source or self.name}{at}: unknown part {str(name)[:MAX_NAME_CHARS]!r}; "
                f"the parts are {short_list(self.parts)}"
            ) from None

    def find_part(self, name: str) -> str | None:
        """Like :meth:`resolve_part` but returns None for an unknown name."""
        return self.aliases.get(name_key(name))

    def attribute(self, *names: str) -> Attribute:
        """The attribute of one part or of an unordered pair (names resolved, a,a = a)."""
        resolved = sorted({self.resolve_part(n) for n in names}, key=self.parts.index)
        if not 1 <= len(resolved) <= 2:
            raise UnknownPartError(f"an attribute is one part or a pair, got {names!r}")
        return Attribute(tuple(resolved))

    @cached_property
    def pairs(self) -> tuple[Attribute, ...]:
        return tuple(Attribute(p) for p in itertools.combinations(self.parts, 2))

    def attributes(self, task: Task) -> tuple[Attribute, ...]:
        """Assembly: every pair. Troubleshooting: every pair, then every part."""
        if Task(task) is Task.ASSEMBLY:
            return self.pairs
        return self.pairs + tuple(Attribute((p,)) for p in self.parts)

    def parse_attribute(self, text: str) -> Attribute:
        """Parse ``Cord``, ``Cord-Lightbulb``, ``Cord,Lightbulb`` or ``Cord–Lightbulb``."""
        for sep in (",", "–", "+", "|", "-"):
            if sep in text:
                return self.attribute(*[t for t in text.split(sep) if t.strip()])
        return self.attribute(text)

    # ----- causal models --------------------------------------------------------
    def causal_model(self, task: Task, name: str = EXPERT) -> CausalModel:
        models = self.causal_models.get(Task(task), {})
        try:
            return models[name]
        except KeyError:
            raise UnknownPartError(
                f"{self.name}: no {task} causal model named {name[:MAX_NAME_CHARS]!r}; "
                f"known: {short_list(models) or 'none'}"
            ) from None

    def with_causal_model(self, model: CausalModel) -> ObjectModel:
        """A copy of this object with ``model`` attached (replacing one of the same name)."""
        models = {t: dict(m) for t, m in self.causal_models.items()}
        models.setdefault(model.task, {})[model.name] = model
        return replace(self, causal_models=models)

    def __hash__(self) -> int:
        return hash((self.name, self.source, self.parts))


def build_object(
    *,
    name: str,
    display_name: str | None,
    function: str,
    parts: dict[str, tuple[str, list[str]]],
    connections: list[list[str]],
    assembly_models: dict[str, list],
    problem: str,
    faults: list,
    troubleshooting_models: dict[str, list],
    source: str,
) -> ObjectModel:
    """Resolve names and validate; every problem is an :class:`ObjectFileError` naming the entry."""

    def fail(where: str, what: str) -> ObjectFileError:
        return ObjectFileError(f"{source}: {where}: {what}")

    if not parts:
        raise fail("parts", "the object has no parts; list at least two")
    if len(parts) > MAX_PARTS:
        raise fail("parts", f"{len(parts):,} parts; an object has at most {MAX_PARTS}")

    def named(where: str, text: str) -> str:  # the names rule (causalplan.limits.check_name), for library callers too
        try:
            return check_name(text)
        except ValueError as exc:
            raise fail(where, str(exc)) from None

    listed = [(named(f"parts.{shown_name(p)}", p), f, [named(f"parts.{shown_name(p)}.aliases", a) for a in al])
              for p, (f, al) in parts.items()]
    for task_models in (assembly_models, troubleshooting_models):
        model_names = NameSet()
        for model_name in task_models:
            named("causal_models", model_name)
            if (clash := model_names.clash(model_name, model_name)) is not None:
                other, _, why = clash
                what = f"{other!r} and {model_name!r} are the same name" if why == "is the same name" else f"{model_name!r} {why}"
                raise fail("causal_models", f"{what}; give one of them another name")
            model_names.add(model_name, model_name)
    aliases: dict[str, str] = {}
    names = NameSet()  # one namespace: every part's name and aliases (a look-alike of its own part's is harmless)
    for part, _, part_aliases in listed:
        for alias in [part, *part_aliases]:
            key = name_key(alias)
            if key in aliases and aliases[key] != part:
                raise fail(f"parts.{shown_name(part)}", f"name or alias {alias!r} is also used by {aliases[key]!r}")
            if key in aliases and alias == part:
                raise fail(f"parts.{shown_name(part)}", f"duplicate part {part!r}")
            if (clash := names.clash(alias, part)) is not None:
                other, owner, why = clash
                raise fail(f"parts.{shown_name(part)}", f"name or alias {alias!r} {why}, a name of part {owner!r}; "
                           "names that look the same cannot tell parts apart: rename one of them")
            names.add(alias, part)
            aliases[key] = part
    parts = {p: (f, al) for p, f, al in listed}
    proto = ObjectModel(
        name=name,
        display_name=display_name or name.replace("_", " "),
        function=function,
        parts=tuple(parts),
        part_functions={p: f for p, (f, _) in parts.items()},
        aliases=aliases,
        connections=frozenset(),
        problem=problem,
        faults=(),
        source=source,
    )

    def entries(where: str, items: list, *, pairs_only: bool) -> list[Attribute]:
        if not items:
            raise fail(where, "the list is empty")
        out: list[Attribute] = []
        seen: set[Attribute] = set()
        for i, item in enumerate(items):
            at = f"{where}[{i}]"
            names = [item] if isinstance(item, str) else list(item)
            if not 1 <= len(names) <= 2:
                raise fail(at, f"an entry is a part or a pair of parts, got {item!r}")
            resolved = []
            for n in names:
                part = proto.find_part(n)
                if part is None:
                    raise fail(at, f"unknown part {n!r}; the parts are {short_list(proto.parts)}")
                resolved.append(part)
            if pairs_only and (len(resolved) != 2 or resolved[0] == resolved[1]):
                raise fail(at, f"assembly entries must be two different parts, got {item!r}")
            attr = proto.attribute(*resolved)
            if attr in seen:
                raise fail(at, f"duplicate entry {attr.label!r}")
            seen.add(attr)
            out.append(attr)
        return out

    conn = entries("assembly.connections", connections, pairs_only=True)
    fault_list = entries("troubleshooting.faults", faults, pairs_only=False)
    models: dict[Task, dict[str, CausalModel]] = {Task.ASSEMBLY: {}, Task.TROUBLESHOOTING: {}}
    for task, specs, pairs_only in (
        (Task.ASSEMBLY, assembly_models, True),
        (Task.TROUBLESHOOTING, troubleshooting_models, False),
    ):
        for model_name, items in specs.items():
            where = f"{task}.causal_model" if model_name == EXPERT else f"{task}.causal_models.{model_name}"
            attrs = entries(where, items, pairs_only=pairs_only)
            models[task][model_name] = CausalModel.from_attributes(model_name, task, attrs, source=source)
    return replace(proto, connections=frozenset(conn), faults=tuple(fault_list), causal_models=models)
