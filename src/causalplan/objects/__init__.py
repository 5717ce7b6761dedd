"""Objects: parts, functions, ground truth, fault locations and human causal models."""

from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.basu2025 import (
    Basu2025File,
    basu2025_files,
    read_causal_model,
    read_causal_models,
    write_causal_models,
)
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.loader import CATALOGUE, list_objects, load_object, load_object_file
from causalplan.objects.object_model import EXPERT, ObjectModel
from causalplan.objects.sources import (
    CAUSAL_MODEL_SPECS,
    parse_causal_model_spec,
    resolve_causal_model,
    resolve_causal_models,
)

__all__ = [
    "CATALOGUE",
    "CAUSAL_MODEL_SPECS",
    "EXPERT",
    "Attribute",
    "Basu2025File",
    "CausalModel",
    "ObjectModel",
    "Task",
    "basu2025_files",
    "list_objects",
    "load_object",
    "load_object_file",
    "parse_causal_model_spec",
    "read_causal_model",
    "read_causal_models",
    "resolve_causal_model",
    "resolve_causal_models",
    "write_causal_models",
]
