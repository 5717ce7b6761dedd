"""The catalogue loads, names resolve through aliases, and broken files give clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from causalplan.errors import ObjectFileError, UnknownObjectError, UnknownPartError
from causalplan.objects import CATALOGUE, Attribute, Task, load_object

WALL_LAMP_YAML = """\
name: my_lamp
function: Provide elevated and directed light
parts:
  Backplate: {function: Support elevation and stability, aliases: [backplate]}
  Lamp_body: {function: Adjust light direction, aliases: [lampbody]}
  Lightbulb: {function: Generate light, aliases: [lightbulb]}
  Cord: {function: Supply electricity, aliases: [cord]}
assembly:
  connections: [[Backplate, Lamp_body], [Lamp_body, Lightbulb], [Cord, Lightbulb]]
  causal_model: [[Backplate, Lamp_body], [Lightbulb, Lamp_body], [Cord, Lightbulb]]
troubleshooting:
  problem: No light is being produced
  faults: [Lightbulb, [Cord, Lightbulb], Cord]
  causal_model: [Cord, Lightbulb, [Cord, Lightbulb]]
"""

# (object, parts, true connections, faults) of the built-in objects
SIZES = {
    "wall_lamp": (4, 3, 3),
    "desk_lamp": (6, 5, 7),
    "flashlight": (4, 4, 6),
    "kerosene_lamp": (5, 4, 8),
    "sink": (8, 6, 7),
    "toilet": (10, 11, 12),
    "bicycle": (12, 13, 15),
}


@pytest.mark.parametrize("name", CATALOGUE)
def test_catalogue_objects_load_with_their_sizes(name: str) -> None:
    obj = load_object(name)
    n, k, faults = SIZES[name]
    assert (obj.n_parts, len(obj.connections), len(obj.faults)) == (n, k, faults)
    assert obj.n_pairs == n * (n - 1) // 2
    assert all(obj.part_functions[p] for p in obj.parts) and obj.function
    assert len(obj.attributes(Task.ASSEMBLY)) == obj.n_pairs
    assert len(obj.attributes(Task.TROUBLESHOOTING)) == obj.n_pairs + n


def test_wall_lamp_functions_are_the_papers() -> None:
    obj = load_object("wall_lamp")
    assert obj.function == "Provide elevated and directed light"
    assert obj.part_functions == {
        "Backplate": "Support elevation and stability",
        "Lamp_body": "Adjust light direction",
        "Lightbulb": "Generate light",
        "Cord": "Supply electricity",
    }


def test_aliases_and_case_resolve_to_canonical_names() -> None:
    obj = load_object("bicycle")
    assert obj.resolve_part("rgears") == "Back_Gears"
    assert obj.resolve_part("FRONT_wheel") == "Front_Wheel"
    assert obj.attribute("bwheel", "frame") == Attribute(("Frame", "Back_Wheel"))
    assert obj.attribute("chain", "chain") == Attribute(("Chain",))
    with pytest.raises(UnknownPartError, match="unknown part 'Saddle'"):
        obj.resolve_part("Saddle")


def test_attribute_order_is_pairs_then_parts_as_in_fig8() -> None:
    obj = load_object("wall_lamp")
    labels = [a.label for a in obj.attributes(Task.TROUBLESHOOTING)]
    assert labels == [
        "Backplate-Lamp_body", "Backplate-Lightbulb", "Backplate-Cord", "Lamp_body-Lightbulb",
        "Lamp_body-Cord", "Lightbulb-Cord", "Backplate", "Lamp_body", "Lightbulb", "Cord",
    ]


def test_user_object_file_loads_by_path(tmp_path: Path) -> None:
    path = tmp_path / "my_lamp.yaml"
    path.write_text(WALL_LAMP_YAML)
    obj = load_object(path)
    assert obj.name == "my_lamp" and obj.display_name == "my lamp"
    assert obj.causal_model(Task.ASSEMBLY) .attributes == load_object("wall_lamp").causal_model(Task.ASSEMBLY).attributes


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("[[Backplate, Lamp_body], [Lamp_body, Lightbulb], [Cord, Lightbulb]]",
         "[[Backplate, Lamp_body], [Lamp_body, Bulb], [Cord, Lightbulb]]",
         r"assembly.connections\[1\]: unknown part 'Bulb'"),
        ("  Cord: {function: Supply electricity, aliases: [cord]}",
         "  Cord: {function: Supply electricity, aliases: [lightbulb]}",
         r"parts.Cord: name or alias 'lightbulb' is also used by 'Lightbulb'"),
        ("[[Backplate, Lamp_body], [Lightbulb, Lamp_body], [Cord, Lightbulb]]",
         "[[Backplate, Backplate], [Lightbulb, Lamp_body], [Cord, Lightbulb]]",
         r"assembly.causal_model\[0\]: assembly entries must be two different parts"),
        ("faults: [Lightbulb, [Cord, Lightbulb], Cord]", "faults: []",
         r"troubleshooting.faults: the list is empty"),
        ("problem: No light is being produced\n", "problem: No light is being produced\n  colour: red\n",
         r"troubleshooting.colour: Extra inputs are not permitted"),
        ("name: my_lamp", "name: [my_lamp", r"line \d+: not valid YAML"),
    ],
)
def test_broken_object_files_name_file_and_entry(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in WALL_LAMP_YAML
    path = tmp_path / "broken.yaml"
    path.write_text(WALL_LAMP_YAML.replace(old, new))
    with pytest.raises(ObjectFileError, match=message) as info:
        load_object(path)
    assert str(path) in str(info.value)


def test_unknown_object_names_the_choices() -> None:
    with pytest.raises(UnknownObjectError, match="choose one of wall_lamp"):
        load_object("lava_lamp")
    with pytest.raises(UnknownObjectError, match="no such object file"):
        load_object("missing.yaml")
