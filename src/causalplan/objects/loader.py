"""Load objects: the shipped catalogue by name, or a user's YAML file by path."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from causalplan._yaml import read_yaml_mapping
from causalplan.errors import ObjectFileError, UnknownObjectError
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
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        more = f" (and {len(exc.errors()) - 1} more problems)" if len(exc.errors()) > 1 else ""
        raise ObjectFileError(f"{source}: {loc}: {err['msg']}{more}") from None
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


@lru_cache(maxsize=64)
def _load_cached(key: str, mtime_ns: int) -> ObjectModel:
    """Parsed objects, cached by path and modification time (an edited file is read again)."""
    return load_object_file(key)


def load_object(name_or_path: str | Path) -> ObjectModel:
    """An object by catalogue name (``wall_lamp``) or by the path of a YAML file."""
    key = str(name_or_path)
    path = _catalogue_file(key) if key in CATALOGUE else Path(key)
    if key in CATALOGUE or path.suffix.lower() in {".yaml", ".yml"} or path.exists():
        if not path.is_file():
            raise UnknownObjectError(f"{key}: no such object file")
        return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)
    raise UnknownObjectError(
        f"unknown object {key!r}; choose one of {', '.join(CATALOGUE)} or give the path of an object file"
    )
