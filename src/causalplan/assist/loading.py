"""The object and causal model of a stored session: rebuilt from the session row (an uploaded object's
file text is stored with it, so a session resumes without the file)."""

from __future__ import annotations

import hashlib
import tempfile
from functools import cache
from pathlib import Path
from typing import Any

from causalplan.assist.store import AssistError, SessionRow
from causalplan.objects import CausalModel, ObjectModel, Task, load_object
from causalplan.objects.loader import load_object_file
from causalplan.pomdp.assembly import AssemblyProblem
from causalplan.pomdp.problem import Problem
from causalplan.pomdp.troubleshooting import TroubleshootingProblem


@cache
def _objects_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="causalplan-assist-"))


def object_from_text(text: str, name: str) -> ObjectModel:
    """An object from its file's text (an upload, a stored session), checked as the CLI checks a file;
    errors name ``name``, not the temporary file."""
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in Path(name).name)[:60] or "object.yaml"
    if not safe.lower().endswith((".yaml", ".yml")):
        safe += ".yaml"
    folder = _objects_dir() / digest
    folder.mkdir(exist_ok=True)
    path = folder / safe
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        return load_object_file(path)
    except AssistError:
        raise
    except Exception as exc:
        if hasattr(exc, "args") and exc.args and isinstance(exc.args[0], str) and str(path) in exc.args[0]:
            exc.args = (exc.args[0].replace(str(path), name), *exc.args[1:])
        raise


def session_object(row: SessionRow) -> ObjectModel:
    if row.object_yaml is None:
        return load_object(row.object_source)
    return object_from_text(row.object_yaml, row.object_source)


def causal_model_json(hcm: CausalModel) -> dict[str, Any]:
    return {"name": hcm.name, "source": str(hcm.source), "attributes": sorted(a.label for a in hcm.attributes)}


def causal_model_from_json(obj: ObjectModel, task: Task, data: dict[str, Any]) -> CausalModel:
    attrs = [obj.parse_attribute(label) for label in data.get("attributes", [])]
    return CausalModel.from_attributes(str(data.get("name", "")), task, attrs, source=str(data.get("source", "")))


def assist_problem(obj: ObjectModel, task: Task | str, hcm: CausalModel) -> Problem:
    """The task's POMDP of ``obj`` with no hidden truth: the truth is empty (unknown), the person answers."""
    task = Task(task)
    if task is Task.ASSEMBLY:
        return AssemblyProblem(object=obj, task=task, truth=frozenset(), causal_model=hcm)
    return TroubleshootingProblem(object=obj, task=task, truth=frozenset(), causal_model=hcm, fault=None)
