"""Names (parts, aliases, objects' causal models, planner labels) follow one rule
(``causalplan.limits.check_name``): refused with one line when they hold a lone surrogate, a bidirectional
control, a zero-width or other format character, a private-use or unassigned code point; kept in Unicode
NFC; two names that are the same after NFC and case folding are one name (refused twice). The same rule
holds in the library, the CLI (show, run, experiment run, assist), a config's labels and the web upload."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from causalplan.errors import ConfigError, ObjectFileError
from causalplan.objects import load_object
from causalplan.objects.loader import load_object_file

LAMP = """\
name: my_lamp
function: Give light
parts:
  {a}: {{function: Hold the bulb{aliases}}}
  {b}: {{function: Make light}}
assembly:
  connections: [[{a}, {b}]]
  causal_model: [[{a}, {b}]]{models}
troubleshooting:
  problem: No light
  faults: [{b}]
  causal_model: [{b}]
"""


def lamp(tmp_path: Path, a: str = "Socket", b: str = "Bulb", aliases: str = "", models: str = "") -> Path:
    """An object file whose names are YAML double-quoted scalars (so escapes like \\ud800 reach the loader)."""
    path = tmp_path / "lamp.yaml"
    text = LAMP.format(a=a, b=b, aliases=f", aliases: [{aliases}]" if aliases else "", models=models)
    path.write_text(text, encoding="utf-8")
    return path


BAD_NAMES = [
    ('"\\ud800Plug"', "U+D800 (a lone surrogate)"),
    ('"Plug\\u200b"', "U+200B (an invisible format character)"),  # zero-width space: 'Plug' look-alike
    ('"Plug\\u202e"', "U+202E (a bidirectional control)"),  # right-to-left override
    ('"Plug\\u2066x"', "U+2066 (a bidirectional control)"),
    ('"Plug\\u200ex"', "U+200E (a bidirectional control)"),
    ('"Plug\\u061cx"', "U+061C (a bidirectional control)"),
    ('"Pl\\ufeffug"', "U+FEFF (an invisible format character)"),
    ('"Plug\\ue000"', "U+E000 (a private-use character)"),
    ('"Plug\\u0378"', "U+0378 (an unassigned code point)"),
]


@pytest.mark.parametrize("name, what", BAD_NAMES)
def test_a_part_name_with_an_invisible_or_broken_character_is_refused(tmp_path: Path, name: str, what: str) -> None:
    with pytest.raises(ObjectFileError) as err:
        load_object_file(lamp(tmp_path, a=name))
    message = str(err.value)
    assert what in message and "\n" not in message
    message.encode("utf-8")  # printable: the name is shown escaped


@pytest.mark.parametrize("name, what", BAD_NAMES[:3])
def test_an_alias_an_edge_and_a_causal_model_name_follow_the_same_rule(tmp_path: Path, name: str, what: str) -> None:
    with pytest.raises(ObjectFileError, match="aliases") as err:
        load_object_file(lamp(tmp_path, aliases=name))
    assert what in str(err.value)
    with pytest.raises(ObjectFileError, match="causal_models") as err:
        load_object_file(lamp(tmp_path, models=f"\n  causal_models: {{{name}: [[Socket, Bulb]]}}"))
    assert what in str(err.value)
    path = lamp(tmp_path)
    path.write_text(path.read_text().replace("faults: [Bulb]", f"faults: [{name}]"))
    with pytest.raises(ObjectFileError, match="faults") as err:
        load_object_file(path)
    assert what in str(err.value)


@pytest.mark.parametrize("a, b", [
    ("Plug", "plug"),  # case
    ("Straße", "STRASSE"),  # case folding, not lower(): ß folds to ss
    ('"Caf\\u00e9"', '"Cafe\\u0301"'),  # composed and decomposed é: the same after NFC
])
def test_two_parts_that_are_one_name_after_nfc_and_case_folding_are_refused(tmp_path: Path, a: str, b: str) -> None:
    with pytest.raises(ObjectFileError, match=r"same name|also used|duplicate") as err:
        load_object_file(lamp(tmp_path, a=a, b=b))
    assert "\n" not in str(err.value)


def test_an_alias_or_a_causal_model_that_repeats_a_name_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ObjectFileError, match="also used by"):
        load_object_file(lamp(tmp_path, aliases="BULB"))
    models = "\n  causal_models: {Mine: [[Socket, Bulb]], mine: [[Socket, Bulb]]}"
    with pytest.raises(ObjectFileError, match="same name"):
        load_object_file(lamp(tmp_path, models=models))


def test_names_are_kept_in_nfc_and_found_in_any_form_or_case(tmp_path: Path) -> None:
    obj = load_object_file(lamp(tmp_path, a='"Cafe\\u0301"'))  # decomposed in the file
    assert obj.parts[0] == "Caf\u00e9"  # stored composed
    assert obj.resolve_part("CAFE\u0301") == obj.resolve_part("caf\u00e9") == "Caf\u00e9"


def test_the_rule_itself() -> None:
    from causalplan.limits import check_name, name_key, name_problem

    assert check_name("Cafe\u0301") == "Caf\u00e9"
    assert name_key("Straße") == name_key("STRASSE")
    assert name_problem("Lamp_body") is None and name_problem("Backplate 2") is None and name_problem("Лампа") is None
    with pytest.raises(ValueError, match=r"U\+D800"):
        check_name("\ud800Plug")


def test_a_planner_label_follows_the_rule(tmp_path: Path) -> None:
    from causalplan.experiments import load_config

    def config(labels: list[str]) -> Path:
        path = tmp_path / "c.yaml"
        planners = "".join(f"\n  - {{name: greedy, label: {label}}}" for label in labels)
        path.write_text(f"name: c\nobjects: [wall_lamp]\ntasks: [troubleshooting]\nruns: 1\nplanners:{planners}\n")
        return path

    with pytest.raises(ConfigError, match=r"U\+202E \(a bidirectional control\)"):
        load_config(config(['"greedy\\u202e"']))
    with pytest.raises(ConfigError, match="two planners are called"):
        load_config(config(["Greedy", "GREEDY"]))
    assert [p.label for p in load_config(config(['"Cafe\\u0301"'])).planners] == ["Caf\u00e9"]


@pytest.mark.parametrize("a, b, what", [
    ("Cord", '"\u0421ord"', "U+0421 CYRILLIC CAPITAL LETTER ES"),  # Сord
    ("Backplate", '"\u0412ackplate"', "U+0412 CYRILLIC CAPITAL LETTER VE"),  # Вackplate
    ("Lightbulb", "Lightbu1b", "U+0031 DIGIT ONE"),
    ("Socket", '"S\u043ecket"', "U+043E CYRILLIC SMALL LETTER O"),  # Sоcket
    ("O_ring", "0_ring", "U+0030 DIGIT ZERO"),
    ("Arm", "Arrn", "U+006E LATIN SMALL LETTER N"),  # rn looks like m
])
def test_two_parts_that_look_alike_are_refused_in_one_line_naming_both(tmp_path: Path, a: str, b: str, what: str) -> None:
    with pytest.raises(ObjectFileError) as err:
        load_object_file(lamp(tmp_path, a=a, b=b))
    message = str(err.value)
    shown_b = b.strip('"')
    assert f"{shown_b!r} looks like {a!r} ({what}), a name of part {a!r}" in message, message
    assert "\n" not in message


@pytest.mark.parametrize("a, b", [
    ("Cord", '"\uff23\uff4f\uff52\uff44"'),  # Ｃｏｒｄ, fullwidth: NFKC makes it Cord
    ("Cord", '"\u1d9c\u1d52rd"'),  # ᶜᵒrd, modifier letters
    ("file", '"\ufb01le"'),  # the ﬁ ligature
])
def test_two_parts_that_are_one_name_under_nfkc_are_refused(tmp_path: Path, a: str, b: str) -> None:
    with pytest.raises(ObjectFileError, match=r"is also used by|looks like") as err:
        load_object_file(lamp(tmp_path, a=a, b=b))
    assert repr(a) in str(err.value)


def test_look_alikes_across_aliases_and_causal_models(tmp_path: Path) -> None:
    with pytest.raises(ObjectFileError, match=r"parts.Bulb: name or alias 'Bulb' looks like 'Buӏb' \(U\+006C LATIN SMALL "
                       r"LETTER L\), a name of part 'Socket'"):
        load_object_file(lamp(tmp_path, aliases='"Bu\u04cfb"'))  # Socket's alias Buӏb (Cyrillic palochka) looks like Bulb
    obj = load_object_file(lamp(tmp_path, aliases='"S\u043ecket"'))  # a look-alike of its own part: one part, harmless
    assert obj.resolve_part("S\u043ecket") == "Socket" and obj.find_part("S\u043ecket".upper()) == "Socket"
    models = '\n  causal_models: {Mine: [[Socket, Bulb]], "M\\u0456ne": [[Socket, Bulb]]}'  # Mіne, Ukrainian і
    with pytest.raises(ObjectFileError, match=r"causal_models: 'Mіne' looks like 'Mine' \(U\+0456 CYRILLIC SMALL LETTER "
                       r"BYELORUSSIAN-UKRAINIAN I\)"):
        load_object_file(lamp(tmp_path, models=models))


def test_look_alike_planner_labels_are_refused(tmp_path: Path) -> None:
    from causalplan.experiments import load_config

    path = tmp_path / "c.yaml"
    path.write_text('name: c\nobjects: [wall_lamp]\ntasks: [troubleshooting]\nruns: 1\nplanners:\n'
                    '  - {name: greedy, label: LLM}\n  - {name: random, label: "LL\\u039c"}\n')  # Greek capital Mu
    with pytest.raises(ConfigError, match=r"planners\[1\]: 'LLΜ' looks like 'LLM' \(U\+039C GREEK CAPITAL LETTER MU\)"):
        load_config(path)


def test_the_look_alike_keys() -> None:
    from causalplan.limits import look_alike_keys, name_key

    assert name_key("Ｃｏｒｄ") == name_key("cord") == "cord"
    assert look_alike_keys("Cord") & look_alike_keys("\u0421ord")
    assert look_alike_keys("Backplate") & look_alike_keys("\u0412ackplate")  # as written: В is B, в is not b
    assert not look_alike_keys("Lamp_body") & look_alike_keys("Lamp body")  # what the loose part finder matches
    assert not look_alike_keys("Cord") & look_alike_keys("Card")


def test_the_catalogue_still_loads() -> None:
    assert load_object("wall_lamp").resolve_part("LAMPBODY") == "Lamp_body"
    from causalplan.objects import list_objects
    from causalplan.objects.sources import resolve_causal_models

    for name in list_objects():  # every shipped object, and its attached models, loads under the look-alike rule
        obj = load_object(name)
        assert all(resolve_causal_models(obj, task, model) for task in obj.causal_models for model in obj.causal_models[task])


# ----- the command line: one line, exit 2, for every command that reads the object ---------------------------
def test_a_surrogate_in_an_object_file_is_one_line_for_show_run_experiment_and_assist(tmp_path: Path) -> None:
    path = lamp(tmp_path, a='"\\ud800Plug"')
    config = tmp_path / "grid.yaml"
    config.write_text(f"name: grid\nobjects: [{path}]\ntasks: [troubleshooting]\nruns: 1\nplanners: [{{name: greedy}}]\n")
    commands = {
        "show": ["show", str(path)],
        "run": ["run", "--object", str(path), "--task", "troubleshooting"],
        "experiment run": ["experiment", "run", str(config), "--store", str(tmp_path / "s.sqlite"), "--no-progress"],
        "assist": ["assist", "--object", str(path), "--task", "troubleshooting", "--store", str(tmp_path / "a.sqlite"),
                   "--answers", "q"],
    }
    procs = {what: subprocess.Popen([sys.executable, "-m", "causalplan", *args], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for what, args in commands.items()}
    for what, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert proc.returncode == 2, (what, out, err)
        assert len(lines) == 1 and lines[0].startswith("error: ") and "U+D800" in lines[0], (what, err)
        assert "Traceback" not in err + out, what


# ----- the web upload: 400, no session ------------------------------------------------------------------------
def test_an_upload_with_a_surrogate_is_400_and_creates_no_session(tmp_path: Path) -> None:
    pytest.importorskip("starlette")
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient

    from causalplan.assist import AssistStore
    from causalplan.assist.web import create_app

    store = tmp_path / "assist.sqlite"
    client = TestClient(create_app(str(store)), base_url="http://127.0.0.1")
    for name, what in (BAD_NAMES[0], BAD_NAMES[2]):
        page = client.post("/sessions", data={"task": "troubleshooting", "planner": "greedy"},
                           files={"object_file": ("lamp.yaml", lamp(tmp_path, a=name).read_bytes(), "application/x-yaml")})
        assert page.status_code == 400, page.text
        assert what in page.text
    assert AssistStore(store).sessions() == []
