"""Causal models written by an LLM: prompts, constrained schema, lenient parsing, aggregate and metrics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError
from causalplan.llm import ScriptedBackend
from causalplan.llm.elicit import (
    ElicitStatus,
    aggregate_attributes,
    edge_metrics,
    elicit_causal_model,
    elicitation_messages,
    elicitation_schema,
    elicited_model,
    parse_elicited,
    write_elicitation,
)
from causalplan.objects import Task, load_object, read_causal_models, resolve_causal_models

A, T = Task.ASSEMBLY, Task.TROUBLESHOOTING


@pytest.fixture
def wall():
    return load_object("wall_lamp")


def labels(attrs) -> list[str]:
    return [a.label for a in attrs]


# ----- prompts and schema -----------------------------------------------------------------------
def test_prompts_name_parts_functions_and_the_problem(wall) -> None:
    system, user = elicitation_messages(wall, A)
    assert system.role == "system" and "which pairs of parts connect" in system.content
    assert user.content.startswith("Parts: Backplate, Lamp_body, Lightbulb, Cord\nPart functions: ")
    assert '"Cord": "Supply electricity"' in user.content and "Problem" not in user.content
    system, user = elicitation_messages(wall, T)
    assert "most likely cause first" in system.content and '"causes"' in system.content
    assert user.content.endswith("Problem: No light is being produced")


def test_schema_enumerates_the_objects_attributes(wall) -> None:
    schema = elicitation_schema(wall, A)
    items = schema["properties"]["connections"]["items"]["enum"]
    assert items == [list(p.parts) for p in wall.pairs] and len(items) == 6
    assert schema["properties"]["connections"]["maxItems"] == 6
    causes = elicitation_schema(wall, T)["properties"]["causes"]["items"]["enum"]
    assert causes[-4:] == [["Backplate"], ["Lamp_body"], ["Lightbulb"], ["Cord"]] and len(causes) == 10


# ----- parsing ----------------------------------------------------------------------------------
def test_valid_answer(wall) -> None:
    p = parse_elicited(
        '{"reasoning": "r", "connections": [["Backplate", "Lamp_body"], ["lightbulb", "lampbody"], ["Cord", "Lightbulb"]]}',
        wall, A,
    )
    assert p.status is ElicitStatus.OK and p.reasoning == "r"
    assert labels(p.attributes) == ["Backplate-Lamp_body", "Lamp_body-Lightbulb", "Lightbulb-Cord"]
    assert p.attribute_set == wall.causal_model(A).attributes


def test_partial_answer_drops_and_counts_hallucinated_parts(wall) -> None:
    text = 'Sure!\n```json\n{"connections": [["Cord", "Socket"], ["Cord", "Lightbulb"], ["Switch", "Plug"], ["Cord"]]}\n```'
    p = parse_elicited(text, wall, A)
    assert p.status is ElicitStatus.PARTIAL
    assert labels(p.attributes) == ["Lightbulb-Cord"]
    assert p.hallucinated == ("Socket", "Switch", "Plug")  # dropped, never guessed
    assert p.invalid == ('["Cord"]',)  # a single part is not an assembly edge


def test_only_hallucinated_parts_is_empty_and_garbage_is_unparseable(wall) -> None:
    p = parse_elicited('{"connections": [["Shade", "Base"]]}', wall, A)
    assert (p.status, p.attributes, p.hallucinated) == (ElicitStatus.EMPTY, (), ("Shade", "Base"))
    assert parse_elicited('{"connections": []}', wall, A).status is ElicitStatus.EMPTY
    for text in ("", "I do not know.", "{not json", "[1, 2"):
        assert parse_elicited(text, wall, A).status is ElicitStatus.UNPARSEABLE


def test_lenient_forms(wall) -> None:
    p = parse_elicited('{"edges": ["Backplate-Lamp_body", "Cord, Lightbulb", "Connect(Lamp_body, Lightbulb)"]}', wall, A)
    assert labels(p.attributes) == ["Backplate-Lamp_body", "Lightbulb-Cord", "Lamp_body-Lightbulb"]
    p = parse_elicited("cord,lightbulb|backplate,lampbody", wall, A)  # the authors' line format
    assert labels(p.attributes) == ["Lightbulb-Cord", "Backplate-Lamp_body"] and p.status is ElicitStatus.OK
    p = parse_elicited('{"connections": [{"parts": ["Cord", "Lightbulb"]}, ["Cord", "Lightbulb"]]}', wall, A)
    assert labels(p.attributes) == ["Lightbulb-Cord"]  # a repeat counts once


def test_troubleshooting_keeps_the_ranking_and_parts(wall) -> None:
    p = parse_elicited('{"causes": [["Lightbulb"], ["Cord", "Lightbulb"], ["cord", "cord"], ["Fuse"]]}', wall, T)
    assert labels(p.attributes) == ["Lightbulb", "Lightbulb-Cord", "Cord"]  # most likely first; a,a = the part
    assert p.status is ElicitStatus.PARTIAL and p.hallucinated == ("Fuse",)


# ----- metrics and aggregate --------------------------------------------------------------------
def test_metrics_hand_worked(wall) -> None:
    """Expert {Backplate–Lamp_body, Lamp_body–Lightbulb, Lightbulb–Cord}; model {Backplate–Lamp_body, Backplate–Cord}:
    one true positive, P = 1/2, R = 1/3, F1 = 2·(1/6)/(5/6) = 2/5, Jaccard = 1/4."""
    model = parse_elicited('{"connections": [["Backplate", "Lamp_body"], ["Backplate", "Cord"]]}', wall, A)
    m = edge_metrics(model.attribute_set, wall.causal_model(A))
    assert (m.true_positives, m.model_size, m.reference_size) == (1, 2, 3)
    assert m.precision == pytest.approx(0.5) and m.recall == pytest.approx(1 / 3)
    assert m.f1 == pytest.approx(0.4) and m.jaccard == pytest.approx(0.25)
    empty = edge_metrics(frozenset(), wall.causal_model(A))
    assert (empty.precision, empty.recall, empty.f1, empty.jaccard) == (0.0, 0.0, 0.0, 0.0)
    assert edge_metrics(frozenset(), frozenset()).jaccard == 1.0


def test_aggregate_is_what_at_least_half_the_samples_name(wall) -> None:
    answers = [
        '{"connections": [["Backplate", "Lamp_body"], ["Lamp_body", "Lightbulb"]]}',
        '{"connections": [["Lamp_body", "Lightbulb"], ["Backplate", "Lamp_body"], ["Cord", "Lightbulb"]]}',
        '{"connections": [["Lamp_body", "Lightbulb"], ["Backplate", "Cord"]]}',
        "no answer",
    ]
    parsed = [parse_elicited(a, wall, A) for a in answers]
    # counts: Lamp_body–Lightbulb 3, Backplate–Lamp_body 2 (2·2 ≥ 4), the others 1
    assert labels(aggregate_attributes(parsed)) == ["Lamp_body-Lightbulb", "Backplate-Lamp_body"]
    assert labels(aggregate_attributes(parsed[:3])) == ["Lamp_body-Lightbulb", "Backplate-Lamp_body"]


# ----- eliciting ----------------------------------------------------------------------------------
ANSWERS = [
    '{"reasoning": "a", "connections": [["Backplate", "Lamp_body"], ["Backplate", "Cord"]]}',
    '{"reasoning": "b", "connections": [["Backplate", "Lamp_body"], ["Lamp_body", "Lightbulb"], ["Cord", "Socket"]]}',
    '{"reasoning": "c", "connections": []}',
]


def test_elicit_with_a_scripted_backend(wall) -> None:
    backend = ScriptedBackend(ANSWERS)
    e = elicit_causal_model(wall, A, backend, samples=3, seed=5, llm="scripted", constrained=True)
    assert [m.name for m in e.models] == ["llm:scripted#1", "llm:scripted#2", "llm:scripted#3"]
    assert [str(p.status) for p in e.parsed] == ["ok", "partial", "empty"] and e.hallucinated == 1
    assert [round(m.f1, 4) for m in e.metrics] == [0.4, 0.8, 0.0]
    assert e.aggregate is not None and e.aggregate.name == "llm:scripted"
    assert labels(sorted(e.aggregate.attributes)) == ["Backplate-Lamp_body"]  # 2 of 3 samples
    assert e.aggregate_metrics is not None and e.aggregate_metrics.precision == 1.0
    assert e.aggregate_metrics.recall == pytest.approx(1 / 3) and e.model is e.aggregate
    requests = backend.requests
    assert [r.sample_index for r in requests] == [0, 1, 2]
    assert len({r.settings.seed for r in requests}) == 3  # each sample its own seed
    assert requests[0].settings.response_schema == elicitation_schema(wall, A)
    again = ScriptedBackend(ANSWERS)
    elicit_causal_model(wall, A, again, samples=3, seed=5, constrained=True)
    assert [r.settings for r in again.requests] == [r.settings for r in requests]  # the same seed, the same requests


def test_free_answers_send_no_schema_and_samples_must_be_positive(wall) -> None:
    backend = ScriptedBackend(ANSWERS[:1])
    e = elicit_causal_model(wall, A, backend, samples=1, constrained=False)
    assert backend.requests[0].settings.response_schema is None and e.aggregate is None and e.model is e.models[0]
    with pytest.raises(ConfigError, match="samples must be ≥ 1"):
        elicit_causal_model(wall, A, ScriptedBackend(), samples=0)


def test_written_file_reads_back_and_the_aggregate_is_beside_it(wall, tmp_path: Path) -> None:
    e = elicit_causal_model(wall, A, ScriptedBackend(ANSWERS), samples=3, llm="scripted")
    paths = write_elicitation(tmp_path / "wall.txt", e, wall)
    assert [p.name for p in paths] == ["wall.txt", "wall.aggregate.txt", "wall.elicit.json"]
    back = read_causal_models(paths[0], wall, A)
    assert [m.attributes for m in back] == [m.attributes for m in e.models]
    assert paths[0].read_text().splitlines()[2] == ""  # the empty sample is a blank line
    (agg,) = read_causal_models(paths[1], wall, A)
    assert e.aggregate is not None and agg.attributes == e.aggregate.attributes
    record = json.loads(paths[2].read_text())
    assert [s["raw"] for s in record["samples"]] == ANSWERS and record["samples"][1]["hallucinated"] == ["Socket"]
    assert record["messages"][1]["content"].startswith("Parts: ")


def test_llm_spec_as_a_causal_model_value(wall, tmp_path: Path) -> None:
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(ANSWERS[1:2]))
    (m,) = resolve_causal_models(wall, A, f"llm:scripted:{script}", seed=1, elicit=elicited_model)
    assert m.name == f"llm:scripted:{script}"
    assert labels(sorted(m.attributes)) == ["Backplate-Lamp_body", "Lamp_body-Lightbulb"]


def test_elicit_command_prints_the_metrics(tmp_path: Path) -> None:
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(ANSWERS))
    out = tmp_path / "models" / "wall.txt"
    result = CliRunner().invoke(
        app,
        ["elicit", "--object", "wall_lamp", "--task", "assembly", "--llm", f"scripted:{script}", "--samples", "3",
         "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    rows = {line.split()[0]: line.split() for line in result.output.splitlines() if line.startswith("llm:")}
    first = rows[f"llm:scripted:{script}#1"]
    assert first[1:8] == ["ok", "0", "2", "0.500", "0.333", "0.400", "0.250"]
    assert rows[f"llm:scripted:{script}"][1:7] == ["aggregate", "1", "1.000", "0.333", "0.500", "0.333"]
    assert "hallucinated parts (dropped): 1 — Socket" in result.output
    assert out.is_file() and out.with_name("wall.aggregate.txt").is_file()


@pytest.mark.slow
def test_elicit_with_the_embedded_model(wall, tmp_path: Path, monkeypatch) -> None:
    pytest.importorskip("llama_cpp")
    from causalplan.llm.elicit import elicit_with_spec

    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path))
    e = elicit_with_spec(wall, T, "smollm2", samples=2, seed=0)
    assert len(e.models) == 2 and all(p.status is not ElicitStatus.UNPARSEABLE for p in e.parsed)
    allowed = set(wall.attributes(T))
    assert all(m.attributes <= allowed for m in e.models)
    assert e.hallucinated == 0  # the schema's enum allows only the object's parts
    cached = elicit_with_spec(wall, T, "smollm2", samples=2, seed=0)
    assert cached.raw == e.raw  # the response cache replays the same seed
