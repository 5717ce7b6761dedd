"""Objects: parts, functions, ground truth, fault locations and human causal models."""

from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.basu2025 import BASU2025_FILES, Basu2025File, read_causal_models
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.loader import CATALOGUE, list_objects, load_object, load_object_file
from causalplan.objects.object_model import EXPERT, ObjectModel

__all__ = [
    "BASU2025_FILES",
    "CATALOGUE",
    "EXPERT",
    "Attribute",
    "Basu2025File",
    "CausalModel",
    "ObjectModel",
    "Task",
    "list_objects",
    "load_object",
    "load_object_file",
    "read_causal_models",
]
