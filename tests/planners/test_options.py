"""Declared options: every planner's and backend's options are checked by their declaration, with one line
naming the option, the value and what is allowed; the listings and the reference pages come from the same source."""

from __future__ import annotations

import re
import subprocess
import sys
import typing
from pathlib import Path
from typing import Any, Literal

import annotated_types
import pytest
import yaml
from pydantic.fields import FieldInfo
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError
from causalplan.llm.backends import registry as backend_registry
from causalplan.planners import make_planner
from causalplan.planners import registry as planner_registry
from causalplan.planners.options import GreedyOptions, LLMOptions

README = Path(__file__).resolve().parents[2] / "README.md"


def bad_value(info: FieldInfo) -> Any:
    """A value the declaration must refuse, derived from the field's type and range."""
    return _bad(info.annotation, list(info.metadata))


def _bad(annotation: Any, metadata: list[Any]) -> Any:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, __import__("types").UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if any(typing.get_origin(a) is Literal for a in args):
            return "no-such-choice"  # neither a choice nor a number
        return _bad(args[0], metadata)
    if origin is Literal:
        return "no-such-choice"
    for m in metadata:
        for kind, delta in (("Le", 1), ("Lt", 0), ("Ge", -1), ("Gt", 0)):
            if isinstance(m, getattr(annotated_types, kind)):
                return getattr(m, kind.lower()) + delta
    if annotation in (int, float):
        return "abc"
    if annotation is bool:
        return "maybe"
    if annotation is str:
        return 123
    if annotation is Any:
        return "no-such-backend:x"
    raise AssertionError(f"no bad value for {annotation!r}: add a case to tests/planners/test_options.py")


PLANNER_CASES = [
    pytest.param(name, option, bad_value(field), id=f"{name}.{option}")
    for name, info in {p.name: p for p in planner_registry.BUILTIN}.items()  # not what else is installed
    for option, field in info.options.model_fields.items()
]
BACKEND_SPEC = {"embedded": "smollm2", "openai": "openai:gpt-4o", "scripted": "scripted:{file}"}
BACKEND_CASES = [
    pytest.param(name, option, bad_value(field), id=f"{name}.{option}")
    for name, info in {b.name: b for b in backend_registry.BUILTIN}.items()
    for option, field in info.options.model_fields.items()
]


def test_every_planner_and_backend_declares_options() -> None:
    assert len(PLANNER_CASES) >= 30 and len(BACKEND_CASES) >= 8
    assert {"alpha", "beta", "max_tokens", "step_timeout_s", "retries", "tie_break"} <= set(LLMOptions.model_fields)


@pytest.mark.parametrize(("planner", "option", "value"), PLANNER_CASES)
def test_a_bad_planner_option_is_one_line_naming_it(planner: str, option: str, value: Any) -> None:
    with pytest.raises(ConfigError) as info:
        make_planner(planner, **{option: value})
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"planner {planner}: option {option}={value!r}: "), message


@pytest.mark.parametrize(("backend", "option", "value"), BACKEND_CASES)
def test_a_bad_backend_option_is_one_line_naming_it(backend: str, option: str, value: Any, tmp_path: Path) -> None:
    answers = tmp_path / "answers.json"
    answers.write_text('["Replace(Cord)"]', encoding="utf-8")
    spec = BACKEND_SPEC[backend].format(file=answers)
    assert backend_registry.match_spec(spec)[0].name == backend
    with pytest.raises(ConfigError) as err:  # an option the spec sets (model, file) is refused as contradicting it
        make_planner("llm", llm=spec, **{option: value})
    message = str(err.value)
    assert "\n" not in message and f"(LLM backend {backend})" in message
    assert f"option {option}=" in message, message


@pytest.mark.parametrize(("planner", "option", "value"), PLANNER_CASES[:12])
def test_cli_o_options_go_through_the_declaration(planner: str, option: str, value: Any) -> None:
    r = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "assembly", "--planner", planner,
                                 "-o", f"{option}={yaml.safe_dump(value).splitlines()[0]}"])
    assert r.exit_code == 2, r.output
    assert f"option {option}=" in r.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--planner", "greedy", "--alpha", "2"], "error: planner greedy: option alpha=2.0: must be a number between 0 and 1"),
        (["--planner", "llm+hcm", "--beta", "high"],
         "error: planner llm+hcm: option beta='high': must be a number between 0 and 1 or 'logprobs'"),
        (["--planner", "greedy", "--alpha", "nan"], "error: planner greedy: option alpha=nan: must be a number between 0 and 1"),
        (["--planner", "llm", "--beta", "abc"], "error: planner llm: option beta='abc': must be a number between 0 and 1"),
        (["--planner", "greedy", "-o", "prior=[*a]"], "error: -o prior: '[*a]': line 1: not valid YAML (found undefined alias"),
        (["--planner", "greedy", "--simulations", "10"], "error: planner greedy: unknown option simulations=10"),
    ],
)
def test_cli_bad_options_are_one_line_with_exit_status_2(args: list[str], message: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "causalplan", "run", "--object", "wall_lamp", "--task", "assembly", *args],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), proc.stderr


def test_python_api_and_direct_construction_use_the_declaration() -> None:
    from causalplan.planners.greedy import GreedyPlanner

    with pytest.raises(ConfigError, match=r"^planner greedy: option alpha=2: must be a number between 0 and 1$"):
        make_planner("greedy", alpha=2)
    with pytest.raises(ConfigError, match=r"^planner greedy: option prior='psychic'"):
        GreedyPlanner(prior="psychic")
    planner = make_planner("greedy", alpha=0.8)
    assert planner.settings() == {"prior": "hcm", "alpha": 0.8, "tie_break": "random"}
    assert GreedyOptions().alpha == 0.9


def test_declarations_say_how_planners_run() -> None:
    info = planner_registry.planner_info
    assert info("llm+hcm").runs_in({"llm": "openai:gpt-4o"}) == "thread"
    assert info("llm+hcm").runs_in({"llm": "smollm2"}) == "process"
    assert info("pomcp").runs_in({}) == "process"
    assert (info("llm+hcm").baseline, info("pomcp+hcm").baseline, info("llm").baseline) == ("llm", "pomcp", None)
    assert info("oracle").oracle and not info("greedy").oracle
    assert info("llm").llm and info("llm+hcm").uses_hcm and not info("pomcp").uses_hcm


def test_spec_forms_pick_the_most_specific_backend(tmp_path: Path) -> None:
    match = backend_registry.match_spec
    assert match("smollm2")[0].name == "embedded"
    assert match("openai:my-model.gguf") == (backend_registry.backends()["openai"], {"model": "my-model.gguf"})
    assert match("gguf:/m/x.gguf")[1] == {"model_path": "/m/x.gguf"}
    assert match("/m/x.GGUF")[1] == {"model_path": "/m/x.GGUF"}
    with pytest.raises(ConfigError, match="unknown LLM spec 'gpt-4o'; use one of: smollm2, embedded"):
        match("gpt-4o")


def test_listings_come_from_the_declarations() -> None:
    r = CliRunner().invoke(app, ["planners"])
    assert r.exit_code == 0, r.output
    for info in planner_registry.BUILTIN:
        name = info.name
        assert f"\n{name} — " in "\n" + r.output
        for option in info.options.model_fields:
            assert re.search(rf"^  {re.escape(option)} ", r.output, flags=re.M), option
    r = CliRunner().invoke(app, ["backends"])
    assert r.exit_code == 0 and "--llm openai:MODEL" in r.output and "timeout_s" in r.output


def test_checking_options_imports_no_heavy_dependency_and_builds_nothing() -> None:
    code = (
        "import sys; from causalplan.experiments import load_config; import causalplan.planners.options; "
        "exp = load_config('quick'); assert [p.concurrency for p in exp.planners] == ['process'] * 4; "
        "heavy = {'numba', 'llama_cpp', 'openai'} & set(sys.modules); assert not heavy, heavy; "
        "import causalplan.llm.cache as c; assert not getattr(c, '_OPEN', None)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def wrong_kind(info: FieldInfo) -> Any:
    """A value of the wrong kind that pydantic's lax mode would take (the kind check must refuse it)."""
    kinds = {a for a in typing.get_args(info.annotation) if a is not type(None)} or {info.annotation}
    if kinds & {int, float}:
        return True  # lax pydantic: 1 / 1.0
    if bool in kinds:
        return 1  # lax pydantic: true
    return None


KIND_CASES = [
    pytest.param(name, option, wrong_kind(field), id=f"{name}.{option}")
    for name, info in planner_registry.planners().items()
    for option, field in info.options.model_fields.items()
    if wrong_kind(field) is not None
]


def test_the_kind_check_refuses_what_pydantic_would_coerce() -> None:
    """``make_planner('greedy', alpha=True)`` is not α = 1.0 (the kind check in causalplan/options.py)."""
    with pytest.raises(ConfigError, match=r"^planner greedy: option alpha=True: must be a number between 0 and 1 "
                                          r"\(true / false is not a number\)$"):
        make_planner("greedy", alpha=True)
    with pytest.raises(ConfigError, match=r"option evolve=1: must be true or false \(not 1, 0 or a word\)"):
        make_planner("greedy", evolve=1)
    with pytest.raises(ConfigError, match=r"option simulations='64': must be an integer .*\(a number, not text\)"):
        make_planner("pomcp", simulations="64")
    assert len(KIND_CASES) >= 20


@pytest.mark.parametrize(("planner", "option", "value"), KIND_CASES)
def test_every_option_refuses_a_value_of_the_wrong_kind(planner: str, option: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=rf"^planner {re.escape(planner)}: option {option}={value!r}: must be "):
        make_planner(planner, **{option: value})


NUMBER_CASES = [
    pytest.param(name, option, value, id=f"{name}.{option}={value}")
    for name, info in planner_registry.planners().items()
    for option, field in info.options.model_fields.items()
    if float in typing.get_args(field.annotation) or field.annotation is float
    for value in (float("inf"), float("nan"))
]


def test_infinity_is_not_a_number_an_option_takes() -> None:
    """``exploration`` and ``evolve_weight`` have no upper bound: only ``allow_inf_nan=False`` refuses ∞."""
    with pytest.raises(ConfigError, match=r"^planner pomcp: option exploration=inf: must be a number ≥ 0$"):
        make_planner("pomcp", exploration=float("inf"))
    with pytest.raises(ConfigError, match=r"^planner greedy: option evolve_weight=inf: must be a number > 0$"):
        make_planner("greedy", evolve_weight=float("inf"))
    assert {"exploration", "evolve_weight", "tau", "step_timeout_s"} <= {p.values[1] for p in NUMBER_CASES}


@pytest.mark.parametrize(("planner", "option", "value"), NUMBER_CASES)
def test_every_number_option_refuses_infinity_and_nan(planner: str, option: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"^planner {re.escape(planner)}: option {option}={value!r}: must be "):
        make_planner(planner, **{option: value})
