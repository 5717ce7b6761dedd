"""Bad experiment configs: each is one ConfigError line naming the file, before any episode runs.

The fixture folder tests/fixtures/bad_configs/ is the probe set of hand-written bad configs; its
``expected.tsv`` lists each file with a fragment of the error it must give.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from causalplan.errors import ConfigError
from causalplan.experiments import load_config, validate_config
from causalplan.limits import MAX_EPISODES

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "bad_configs"


def _expected() -> list[tuple[str, str]]:
    rows = (FIXTURES / "expected.tsv").read_text(encoding="utf-8").splitlines()
    return [(name, fragment) for name, fragment in (r.split("\t") for r in rows if r and not r.startswith("#"))]


CASES = _expected()


def test_the_probe_set_is_complete() -> None:
    assert len(CASES) >= 39
    assert {name for name, _ in CASES} == {p.name for p in FIXTURES.glob("*.yaml")}


@pytest.mark.parametrize(("name", "fragment"), CASES, ids=[n for n, _ in CASES])
def test_bad_config_is_one_line_naming_the_file(name: str, fragment: str) -> None:
    path = FIXTURES / name
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert fragment in message
    assert "\n" not in message and len(message) < 500


def test_greedy_alpha_2_fails_validation_before_any_episode(tmp_path: Path) -> None:
    from causalplan.experiments import run_experiment

    store = tmp_path / "s.sqlite"
    with pytest.raises(ConfigError, match=r"planners\[0\] \(greedy\)\.options: .*alpha=2"):
        run_experiment(load_config(FIXTURES / "greedy_alpha_2.yaml"), store, workers=1, progress=False)
    assert not store.exists()


def test_the_grid_limit_is_counted_not_expanded() -> None:
    base = {"name": "g", "objects": ["wall_lamp"], "tasks": ["assembly"], "planners": [{"name": "greedy"}]}
    assert validate_config({**base, "runs": MAX_EPISODES}).config.runs == MAX_EPISODES  # exactly the limit: fine
    with pytest.raises(ConfigError, match=r"runs: the grid has 1,000,001 episodes; at most 1,000,000"):
        validate_config({**base, "runs": MAX_EPISODES + 1})
    with pytest.raises(ConfigError, match=r"the grid has 1(,000){10} episodes"):
        validate_config({**base, "runs": 10**30})


def test_an_oversized_config_file_is_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump({"objects": ["wall_lamp"], "planners": [{"name": "greedy"}],
                                    "description": "x" * 2_000_000}), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"big\.yaml: the file is larger than 1 MiB"):
        load_config(path)


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(None, "not UTF-8 text"), (b'{"next_step": ', b"neither JSON nor JSON lines".decode())],
    ids=["not-utf8", "not-json"],
)
def test_a_bad_scripted_answers_file_fails_validation_before_any_episode(
    tmp_path: Path, content: bytes | None, fragment: str
) -> None:
    """The file a scripted backend names is read when the config is checked, not at the first
    episode (where 'rerun to resume' would fail again)."""
    from causalplan.experiments import run_experiment

    answers = FIXTURES / "not_utf8_answers.json"
    if content is not None:
        answers = tmp_path / "answers.json"
        answers.write_bytes(content)
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({
        "name": "probe", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1,
        "planners": [{"name": "llm", "options": {"llm": f"scripted:{answers}"}}],
    }), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(config)
    message = str(info.value)
    assert message.startswith(f"{config}: planners[0] (llm).options: ") and fragment in message, message
    assert "\n" not in message
    store = tmp_path / "s.sqlite"
    with pytest.raises(ConfigError):
        run_experiment(config, store, workers=1, progress=False)
    assert not store.exists()
