"""Reader for the causal-model files published by Basu et al. (2025).

One causal model per line; edges ``a,b`` separated by ``|``; ``a,a`` marks the part
``a`` itself. Names are the short ids (``lampbody``), resolved through the object's
aliases. Blank lines are skipped (line numbers in errors still count them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from causalplan.errors import ObjectFileError
from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import ObjectModel


def parse_line(line: str, obj: ObjectModel, task: Task, where: str) -> frozenset[Attribute]:
    """The attributes of one ``a,b|c,d|e,e`` line."""
    attrs: set[Attribute] = set()
    for k, edge in enumerate(e for e in line.strip().split("|") if e.strip()):
        names = [n.strip() for n in edge.split(",")]
        if len(names) != 2 or not all(names):
            raise ObjectFileError(f"{where}: edge {k + 1} {edge!r} is not of the form a,b")
        parts = []
        for n in names:
            part = obj.find_part(n)
            if part is None:
                raise ObjectFileError(
                    f"{where}: edge {k + 1} {edge!r}: {n!r} is not a part of {obj.name} "
                    f"({', '.join(obj.parts)})"
                )
            parts.append(part)
        attr = obj.attribute(*parts)
        if task is Task.ASSEMBLY and not attr.is_pair:
            raise ObjectFileError(f"{where}: edge {k + 1} {edge!r} marks a part; assembly models link pairs")
        attrs.add(attr)
    return frozenset(attrs)


def read_causal_models(
    path: str | Path, obj: ObjectModel, task: Task | str, name: str | None = None
) -> list[CausalModel]:
    """Every model in a basu2025-format file, named ``{name}:{line}`` (name defaults to the file stem)."""
    path = Path(path)
    task = Task(task)
    base = name or path.stem
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ObjectFileError(f"{path}: cannot read the file ({exc.strerror})") from None
    models = []
    for i, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        attrs = parse_line(line, obj, task, f"{path}:{i}")
        models.append(CausalModel(name=f"{base}:{i}", task=task, attributes=attrs, source=f"{path}:{i}"))
    if not models:
        raise ObjectFileError(f"{path}: no causal model in the file (expected one a,b|c,d line per model)")
    return models


@dataclass(frozen=True)
class Basu2025File:
    path: str  # relative to the basu2025 folder
    object: str
    task: Task
    kind: str  # expert, crowd, chatgpt, aggregate, ensemble
    models: int


def _files() -> tuple[Basu2025File, ...]:
    A, T = Task.ASSEMBLY, Task.TROUBLESHOOTING
    rows = [
        ("assembly/ground_truth_causal_wall.txt", "wall_lamp", A, "expert", 1),
        ("assembly/ground_truth_causal_desk.txt", "desk_lamp", A, "expert", 1),
        ("assembly/ground_truth_causal_flash.txt", "flashlight", A, "expert", 1),
        ("assembly/ground_truth_causal_kero.txt", "kerosene_lamp", A, "expert", 1),
        ("assembly/sink 1 GT_GT__planner_embeddings.txt", "sink", A, "expert", 1),
        ("assembly/sink 2 GT_GT__planner_embeddings.txt", "sink", A, "expert", 1),
        ("assembly/toilet GT_GT__planner_embeddings.txt", "toilet", A, "expert", 1),
        ("assembly/bicycle GT_GT__planner_embeddings.txt", "bicycle", A, "expert", 1),
        ("assembly/Wall (Final)_planner_embeddings.txt", "wall_lamp", A, "crowd", 100),
        ("assembly/Desk (Final)_planner_embeddings.txt", "desk_lamp", A, "crowd", 100),
        ("assembly/Flash (Final)_planner_embeddings.txt", "flashlight", A, "crowd", 99),
        ("assembly/Kerosene (Final)_planner_embeddings.txt", "kerosene_lamp", A, "crowd", 100),
        ("assembly/Survey 2024-07 Sink_planner_embeddings.txt", "sink", A, "crowd", 42),
        ("assembly/Survey 2024-07 Toilet_planner_embeddings.txt", "toilet", A, "crowd", 41),
        ("assembly/Survey 2024-07 Bicycle_planner_embeddings.txt", "bicycle", A, "crowd", 37),
    ]
    lamps = {"Wall": "wall_lamp", "Desk": "desk_lamp", "Flash": "flashlight", "Kero": "kerosene_lamp"}
    chatgpt = {"Wall": "Wall", "Desk": "Desk", "Flash": "Flash", "Kero": "Kerosene"}
    for short, obj in lamps.items():
        rows.append((f"assembly/ChatGPT {chatgpt[short]} (Final)_planner_embeddings.txt", obj, A, "chatgpt", 1))
        low = short.lower()
        rows.append((f"troubleshooting/ground_truth_causal_{low}_troubleshooting.txt", obj, T, "expert", 1))
        rows.append((f"troubleshooting/Troubleshooting {short}_planner_embeddings.txt", obj, T, "crowd", 100))
        rows.append((f"troubleshooting/Troubleshooting {short} Agg Subject_planner_embeddings.txt", obj, T, "aggregate", 1))
        rows.append((f"troubleshooting/Troubleshooting {short} ChatGPT_planner_embeddings.txt", obj, T, "chatgpt", 1))
        rows.append((f"troubleshooting/Troubleshooting {short} Ensemble_planner_embeddings.txt", obj, T, "ensemble", 1))
    return tuple(Basu2025File(*r) for r in rows)


#: Every file of the authors' public data, with its object, task, kind and model count.
BASU2025_FILES: tuple[Basu2025File, ...] = _files()
