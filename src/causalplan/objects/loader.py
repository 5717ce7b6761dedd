"""Load objects: the shipped catalogue by name, or a user's YAML file by path."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from causalplan._yaml import read_yaml_mapping
from causalplan.errors import ObjectFileError, UnknownObjectError, did_you_mean
from causalplan.limits import MAX_NAME_CHARS, has_control_chars, short_list, shown_name
from causalplan.objects.object_model import EXPERT, ObjectModel, build_object
from causalplan.objects.spec import ObjectFile

#: The seven objects of the paper, in the order its figures list them.
CATALOGUE = ("wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp", "bicycle", "sink", "toilet")


def _catalogue_file(name: str) -> Path:
    return Path(str(resources.files("causalplan.objects") / "data" / f"{name}.yaml"))


def list_objects() -> list[str]:
    """Names of the objects shipped with causalplan."""
    return list(CATALOGUE)


def load_object_file(path: str | Path) -> ObjectModel:
    """Read and validate one object file; errors name the file and the entry."""
    path = Path(path)
    source = str(path)
    raw = read_yaml_mapping(path, ObjectFileError, "name, parts, assembly, troubleshooting")
    try:
        spec = ObjectFile.model_validate(raw)
    except ValidationError as exc:
        raise ObjectFileError(f"{source}: {validation_message(exc)}") from None
    return build_object(
        name=spec.name,
        display_name=spec.display_name,
        function=spec.function,
        parts={p: (s.function, s.aliases) for p, s in spec.parts.items()},
        connections=spec.assembly.connections,
        assembly_models={EXPERT: spec.assembly.causal_model, **spec.assembly.causal_models},
        problem=spec.troubleshooting.problem,
        faults=spec.troubleshooting.faults,
        troubleshooting_models={EXPERT: spec.troubleshooting.causal_model, **spec.troubleshooting.causal_models},
        source=source,
    )


def _loc_part(x: object) -> str:
    """One element of an error location, printable on one line (odd names quoted with escapes, and cut)."""
    return shown_name(x)


def validation_message(exc: ValidationError) -> str:
    """``where: what`` of the first problem pydantic found (with a count of the others), on one line."""
    errors = exc.errors()
    err = errors[0]
    loc = [x for x in err["loc"] if x != "[key]"]
    where = "".join(f"[{x}]" if isinstance(x, int) else f".{_loc_part(x)}" for x in loc).lstrip(".") or "(top level)"
    msg = " ".join(str(err["msg"]).removeprefix("Value error, ").split())
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    return f"{where}: {msg}{more}"


@lru_cache(maxsize=64)
def _load_cached(key: str, mtime_ns: int) -> ObjectModel:
    """Parsed objects, cached by path and modification time (an edited file is read again)."""
    return load_object_file(key)


def _display_names() -> dict[str, str]:
    """The catalogue's display names (``wall lamp``) → its names, for "did you mean"."""
    return {load_object(name).display_name: name for name in CATALOGUE}


def catalogue_name(text: str) -> str | None:
    """The catalogue name a person means: in any case, with spaces or hyphens for underscores — the
    display name ``causalplan objects`` prints (``Wall lamp`` → ``wall_lamp``); None if it names none."""
    key = "_".join(text.strip().lower().replace("-", " ").replace("_", " ").split())
    return key if key in CATALOGUE else None


def load_object(name_or_path: str | Path) -> ObjectModel:
    """An object by catalogue name (``wall_lamp``; any case, or its display name ``wall lamp``) or by the
    path of a YAML file (an existing file wins over a catalogue name written differently)."""
    key = str(name_or_path)
    if key not in CATALOGUE and len(key) <= MAX_NAME_CHARS and not has_control_chars(key) and not Path(key).exists():
        key = catalogue_name(key) or key
    path = _catalogue_file(key) if key in CATALOGUE else Path(key)
    if key in CATALOGUE or path.suffix.lower() in {".yaml", ".yml"} or path.exists():
        if not path.is_file():
            raise UnknownObjectError(f"{repr(key) if has_control_chars(key) else key}: no such object file")
        return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)
    raise UnknownObjectError(
        f"unknown object {key[:MAX_NAME_CHARS]!r}{did_you_mean(key.replace(' ', '_'), CATALOGUE, _display_names())}; "
        "choose one of "
        f"{short_list(CATALOGUE)} or give the path of an object file"
    )
