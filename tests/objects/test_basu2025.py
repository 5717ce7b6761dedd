"""Every causal-model file of the authors' public data loads against its object."""

from __future__ import annotations

from pathlib import Path

import pytest

from authors_data import authors_data
from causalplan.errors import ObjectFileError
from causalplan.objects import Task, basu2025_files, load_object, read_causal_models

_DATA = authors_data(Path(__file__).resolve().parents[2].parent / "shared")
FILES = basu2025_files(_DATA) if (_DATA / "README.md").is_file() else [
    pytest.param(None, marks=pytest.mark.skip(reason=f"the authors' data is not here ({_DATA}, not fetched)"))]


@pytest.mark.parametrize("entry", FILES, ids=lambda e: getattr(e, "path", "no-data"))
def test_every_file_loads_with_its_participant_count(basu2025_dir: Path, entry) -> None:
    """One model per line; the manifest counts the non-empty ones (flashlight assembly: 100 lines,
    line 84 blank, 99 models) — a blank line is a participant with an empty model."""
    obj = load_object(entry.object)
    path = basu2025_dir / entry.path
    models = read_causal_models(path, obj, entry.task)
    assert len(models) == len(path.read_text(encoding="utf-8-sig").splitlines())
    assert sum(1 for m in models if m.attributes) == entry.models
    attrs = set(obj.attributes(entry.task))
    assert all(m.attributes <= attrs for m in models)


def test_the_manifest_covers_every_file(basu2025_dir: Path) -> None:
    on_disk = {str(p.relative_to(basu2025_dir)) for p in basu2025_dir.rglob("*.txt")}
    assert on_disk == {e.path for e in basu2025_files(basu2025_dir)}


@pytest.mark.parametrize(
    ("path", "obj", "task", "model"),
    [
        ("assembly/ground_truth_causal_wall.txt", "wall_lamp", Task.ASSEMBLY, "expert"),
        ("assembly/ground_truth_causal_desk.txt", "desk_lamp", Task.ASSEMBLY, "expert"),
        ("assembly/ground_truth_causal_flash.txt", "flashlight", Task.ASSEMBLY, "expert"),
        ("assembly/ground_truth_causal_kero.txt", "kerosene_lamp", Task.ASSEMBLY, "expert"),
        ("assembly/sink 1 GT_GT__planner_embeddings.txt", "sink", Task.ASSEMBLY, "expert"),
        ("assembly/sink 2 GT_GT__planner_embeddings.txt", "sink", Task.ASSEMBLY, "sink_2"),
        ("assembly/toilet GT_GT__planner_embeddings.txt", "toilet", Task.ASSEMBLY, "expert"),
        ("assembly/bicycle GT_GT__planner_embeddings.txt", "bicycle", Task.ASSEMBLY, "expert"),
        ("troubleshooting/ground_truth_causal_wall_troubleshooting.txt", "wall_lamp", Task.TROUBLESHOOTING, "expert"),
        ("troubleshooting/ground_truth_causal_desk_troubleshooting.txt", "desk_lamp", Task.TROUBLESHOOTING, "expert"),
        ("troubleshooting/ground_truth_causal_flash_troubleshooting.txt", "flashlight", Task.TROUBLESHOOTING, "expert"),
        ("troubleshooting/ground_truth_causal_kero_troubleshooting.txt", "kerosene_lamp", Task.TROUBLESHOOTING, "expert"),
    ],
)
def test_shipped_expert_models_equal_the_authors_files(basu2025_dir: Path, path, obj, task, model) -> None:
    o = load_object(obj)
    (from_file,) = read_causal_models(basu2025_dir / path, o, task)
    assert from_file.attributes == o.causal_model(task, model).attributes


def test_crowd_line_resolves_short_ids(basu2025_dir: Path) -> None:
    obj = load_object("wall_lamp")
    models = read_causal_models(basu2025_dir / "assembly/Wall (Final)_planner_embeddings.txt", obj, Task.ASSEMBLY)
    assert models[0].name.endswith(":1") and models[0].source.endswith(":1")
    attached = obj.with_causal_model(models[0])
    assert attached.causal_model(Task.ASSEMBLY, models[0].name) is models[0]


def test_bad_line_names_file_line_and_edge(tmp_path: Path) -> None:
    obj = load_object("wall_lamp")
    path = tmp_path / "models.txt"
    path.write_text("cord,lightbulb|backplate,lampbody\ncord,lightbulb|socket,lampbody\n")
    with pytest.raises(ObjectFileError, match=r"models.txt:2: edge 2 'socket,lampbody': 'socket' is not a part"):
        read_causal_models(path, obj, Task.ASSEMBLY)
    path.write_text("cord,cord\n")
    with pytest.raises(ObjectFileError, match="marks a part; assembly models link pairs"):
        read_causal_models(path, obj, Task.ASSEMBLY)
