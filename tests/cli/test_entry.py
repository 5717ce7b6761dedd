"""The entry point and the lazy package: ``import causalplan`` and the command line's entry point import
nothing slow; every public name still loads on first use; ``causalplan.cli.app`` is the typer app whichever
module of the command line was imported first; the console script is the entry point's ``main``."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import causalplan
from causalplan.cli.entry import early_line

ROOT = Path(__file__).resolve().parents[2]


def _python(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_import_causalplan_and_the_entry_point_load_nothing_slow() -> None:
    out = _python("import sys, causalplan, causalplan.cli, causalplan.cli.entry, causalplan.cli.working\n"
                  "print(' '.join(sorted(sys.modules)))")
    loaded = set(out.split())
    slow = {"numpy", "typer", "rich", "yaml", "pydantic", "sqlalchemy", "causalplan.objects", "causalplan.pomdp",
            "causalplan.planners", "causalplan.cli.application"}
    assert not slow & loaded, sorted(slow & loaded)


def test_every_public_name_loads_and_is_listed() -> None:
    for name in causalplan.__all__:
        assert getattr(causalplan, name) is not None, name
    assert set(causalplan.__all__) <= set(dir(causalplan))
    from causalplan import Problem, load_object
    from causalplan.objects import load_object as the_loader
    from causalplan.pomdp import Problem as the_problem

    assert load_object is the_loader and Problem is the_problem
    assert causalplan.objects.load_object is the_loader  # a subpackage as an attribute, as before
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        _ = causalplan.nothing_here


def test_cli_app_is_the_typer_app_whichever_module_came_first() -> None:
    """``causalplan.cli.app`` is built on first use; a command module imported before must not shadow it."""
    out = _python("import causalplan.cli.assist_cmd, causalplan.cli.application\n"
                  "from causalplan.cli import app\nimport causalplan.cli as cli\n"
                  "print(type(app).__name__, cli.app is app, sorted(c.name for c in app.registered_commands)[:3],"
                  " [g.name for g in app.registered_groups])")
    assert out.split()[:2] == ["CausalplanApp", "True"] and "'assist'" in out and "['experiment', 'data', 'plugins']" in out


def test_the_console_script_is_the_entry_point() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["scripts"]
    assert scripts["causalplan"] == "causalplan.cli.entry:main"


@pytest.mark.parametrize(
    ("args", "what"),
    [
        (["assist", "--object", "wall_lamp", "--task", "troubleshooting"], "starting the session"),
        (["assist", "--resume", "3"], "loading session 3"),
        (["assist", "--resume=4", "--store", "x.sqlite"], "loading session 4"),
        (["assist", "--list"], None),
        (["assist", "--object", "x", "--help"], None),
        (["run", "--object", "wall_lamp"], None),
        (["--version"], None),
        ([], None),
    ],
)
def test_which_commands_draw_the_line_early(args: list[str], what: str | None) -> None:
    assert early_line(args) == what


def test_other_commands_behave_as_before_through_the_entry_point(tmp_path: Path) -> None:
    """Version, help, a one-line usage error with exit 2, through ``python -m causalplan`` (the entry point)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "causalplan", *args], capture_output=True, text=True,
                              timeout=120, env=env, cwd=tmp_path)

    version = run("--version")
    assert (version.returncode, version.stdout) == (0, f"causalplan {causalplan.__version__}\n")
    bad = run("assist", "--colour", "red")
    assert bad.returncode == 2 and bad.stderr == "error: No such option: --colour\n" and bad.stdout == ""
    helped = run("--help")
    assert helped.returncode == 0 and "assist" in helped.stdout and "experiment" in helped.stdout


def test_a_worker_process_loads_no_store_runner_or_config_schema() -> None:
    """What a local worker imports to play episodes (the executors module: its initializer and ``play_chunk``) loads
    neither SQLAlchemy nor the runner, the store or the config schema (before, the package's ``__init__`` imported
    them all: about half a worker's start)."""
    out = _python("import sys, causalplan.experiments.executors\nprint(' '.join(sorted(sys.modules)))")
    loaded = set(out.split())
    slow = {"sqlalchemy", "causalplan.experiments.runner", "causalplan.experiments.store",
            "causalplan.experiments.config", "causalplan.experiments.ray_executor"}
    assert not slow & loaded, sorted(slow & loaded)


def test_every_public_name_of_the_experiments_package_loads_and_is_listed() -> None:
    import causalplan.experiments as experiments
    from causalplan.experiments.store import Store

    for name in experiments.__all__:
        assert getattr(experiments, name) is not None, name
    assert set(experiments.__all__) <= set(dir(experiments))
    assert experiments.Store is Store and experiments.store.Store is Store  # a submodule as an attribute
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        _ = experiments.nothing_here
