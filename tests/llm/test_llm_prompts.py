"""The prompts of Figure 1 and Fig. 8: golden text, static prefix, history format."""

from __future__ import annotations

from pathlib import Path

import pytest

from causalplan import assembly_problem, load_object, troubleshooting_problem
from causalplan.llm.prompts import HistoryEntry, build_messages, format_history, render

GOLDEN = Path(__file__).resolve().parents[1] / "golden"


@pytest.fixture(scope="module")
def lamp():
    return load_object("wall_lamp")


def test_troubleshooting_prompt_matches_golden(lamp):
    """The wall-lamp prompt after Fig. 8's first step (Replace(Cord) failed)."""
    messages = build_messages(lamp, "troubleshooting", [HistoryEntry("Replace(Cord)", False)])
    text = render(messages)
    golden = GOLDEN / "wall_lamp_troubleshooting_prompt.txt"
    assert text == golden.read_text(encoding="utf-8"), f"prompt changed; if intended, rewrite {golden}"


def test_fig8_user_part(lamp):
    user = build_messages(lamp, "troubleshooting", [HistoryEntry("Replace(Cord)", False)])[1].content
    assert user.startswith("Parts: Backplate, Lamp_body, Lightbulb, Cord\n")
    assert '"wall lamp (whole object)": "Provide elevated and directed light"' in user
    assert "Problem: No light is being produced\nStatus: Error not found yet. Troubleshooting In Progress" in user
    assert user.endswith("History:\nSTEP 1:\nACTION: Replace(Cord)\nOBSERVATION: Failure")


def test_assembly_prompt_follows_figure_1(lamp):
    system, user = build_messages(lamp, "assembly", [])
    assert system.content.startswith("[Task Description]: You are currently helping the user assemble a wall lamp.")
    assert '"Connect(part a, part b)" - This action asks the user to connect parts a and b together.' in system.content
    assert "Repeating a suggestion is illegal." in system.content
    assert "Problem:" not in user.content
    assert "Status: All connections have not been found yet. Assembly In Progress" in user.content


def test_static_text_first_history_last(lamp):
    """Consecutive prompts share everything but the newest history entry (KV-cache reuse)."""
    h1 = [HistoryEntry("Connect(Backplate, Lamp_body)", True)]
    h2 = [*h1, HistoryEntry("Connect(Cord, Lightbulb)", False)]
    a, b = (render(build_messages(lamp, "assembly", h)) for h in (h1, h2))
    assert b.startswith(a)
    assert b[len(a) :] == "\nSTEP 2:\nACTION: Connect(Cord, Lightbulb)\nOBSERVATION: Failure"


def test_history_format():
    assert format_history([HistoryEntry("Replace(Cord)", False), HistoryEntry("Replace(Lightbulb)", True)]) == (
        "STEP 1:\nACTION: Replace(Cord)\nOBSERVATION: Failure\nSTEP 2:\nACTION: Replace(Lightbulb)\nOBSERVATION: Success"
    )


def test_every_catalogue_object_renders():
    for name in ("bicycle", "toilet", "sink", "desk_lamp", "flashlight", "kerosene_lamp"):
        obj = load_object(name)
        for problem in (assembly_problem(obj), troubleshooting_problem(obj, obj.faults[0])):
            text = render(build_messages(obj, problem.task, []))
            assert obj.display_name in text and all(p in text for p in obj.parts)
