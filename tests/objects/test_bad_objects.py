"""Bad object files: each is one ObjectFileError line naming the file (tests/fixtures/bad_objects/).

The fixture folder holds hand-written bad object files; ``expected.tsv`` lists each
file with a fragment of the error it must give. Large inputs are generated here instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan._yaml import load_yaml_text
from causalplan.cli import app
from causalplan.errors import ObjectFileError
from causalplan.limits import MAX_PARTS, MAX_YAML_BYTES
from causalplan.objects import load_object, load_object_file

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "bad_objects"


def _expected() -> list[tuple[str, str]]:
    rows = (FIXTURES / "expected.tsv").read_text(encoding="utf-8").splitlines()
    return [(name, fragment) for name, fragment in (r.split("\t") for r in rows if r and not r.startswith("#"))]


CASES = _expected()


def test_the_probe_set_is_complete() -> None:
    listed = {name for name, _ in CASES}
    assert len(CASES) >= 40
    assert listed == {p.name for p in FIXTURES.glob("*.yaml")}  # every file has an expectation


@pytest.mark.parametrize(("name", "fragment"), CASES, ids=[n for n, _ in CASES])
def test_bad_object_file_is_one_line_naming_the_file(name: str, fragment: str) -> None:
    path = FIXTURES / name
    with pytest.raises(ObjectFileError) as info:
        load_object_file(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert fragment in message
    assert "\n" not in message and "\r" not in message and len(message) < 400


GOOD_OBJECT = """\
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


def _good_object() -> str:
    return GOOD_OBJECT


@pytest.mark.parametrize(
    ("what", "make"),
    [
        ("a 10 MB part function", lambda base: base.replace("Supply electricity", "x" * 10_000_000)),
        ("420,000 parts", lambda base: base.replace("parts:\n", "parts:\n" + "".join(
            f"  P{i}: {{function: f}}\n" for i in range(420_000)))),
        ("a file just over the limit", lambda base: base + "#" * MAX_YAML_BYTES + "\n"),
    ],
)
def test_oversized_files_are_refused_before_parsing(tmp_path: Path, what: str, make) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text(make(_good_object()), encoding="utf-8")
    with pytest.raises(ObjectFileError, match=r"huge\.yaml: the file is larger than 1 MiB") as info:
        load_object_file(path)
    assert len(str(info.value)) < 200


def test_the_part_limit_is_exactly_64(tmp_path: Path) -> None:
    base = _good_object()
    for n, ok in ((MAX_PARTS - 4, True), (MAX_PARTS - 3, False)):  # the object has 4 parts already
        extra = "".join(f"  P{i:02d}: {{function: Part {i}}}\n" for i in range(n))
        path = tmp_path / f"parts_{n}.yaml"
        path.write_text(base.replace("parts:\n", "parts:\n" + extra), encoding="utf-8")
        if ok:
            assert load_object_file(path).n_parts == MAX_PARTS
        else:
            with pytest.raises(ObjectFileError, match="at most 64 items"):
                load_object_file(path)


def test_duplicate_keys_are_found_but_merge_keys_still_work() -> None:
    merged = load_yaml_text("base: &b {x: 1, y: 2}\nd:\n  <<: *b\n  x: 3\n")
    assert merged["d"] == {"x": 3, "y": 2}
    with pytest.raises(Exception, match=r"duplicate key 'x' \(first on line 2\)"):
        load_yaml_text("d:\n  x: 1\n  x: 2\n")


def test_a_utf8_bom_and_non_ascii_names_are_fine(tmp_path: Path) -> None:
    path = tmp_path / "bom.yaml"
    text = _good_object().replace("Generate light", "Génère la lumière")
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert load_object_file(path).part_functions["Lightbulb"] == "Génère la lumière"


MARKUP_OBJECT = """\
name: markup_lamp
function: "[bold]Light[/bold] [/oops]"
parts:
  "[/bold]": {function: "[/oops] and [red]more[/red]", aliases: ["[i]"]}
  Cord: {function: Supply electricity}
assembly:
  connections: [["[/bold]", Cord]]
  causal_model: [["[/bold]", Cord]]
troubleshooting:
  problem: "[/]"
  faults: ["[/bold]", Cord]
  causal_model: [Cord]
"""


def test_show_prints_rich_markup_in_user_text_literally(tmp_path: Path) -> None:
    path = tmp_path / "markup.yaml"
    path.write_text(MARKUP_OBJECT, encoding="utf-8")
    assert load_object(path).parts == ("[/bold]", "Cord")
    result = CliRunner().invoke(app, ["show", str(path)])
    assert result.exit_code == 0, result.output
    for text in ("[/bold]", "[/oops] and [red]more[/red]", "[bold]Light[/bold] [/oops]", "problem: [/]", "[i]"):
        assert text in result.output
