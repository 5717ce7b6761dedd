"""Command-line interface: ``causalplan objects | show | references | planners | backends | plugins | run | elicit |
experiment | report | failures | status | assist | serve | data | doctor``.

``causalplan.cli.app`` (the typer app with every command) is built on first use: importing a module of the
command line (the entry point, :mod:`causalplan.cli.working`) imports neither typer nor the commands.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from causalplan.cli.application import app


def _app() -> Any:
    """The typer app, with every command module imported (each registers its commands on it)."""
    from causalplan.cli import assist_cmd as _assist_cmd  # noqa: F401
    from causalplan.cli import doctor_cmd as _doctor_cmd  # noqa: F401
    from causalplan.cli import elicit_cmd as _elicit_cmd  # noqa: F401
    from causalplan.cli import failures_cmd as _failures_cmd  # noqa: F401
    from causalplan.cli import objects_cmd as _objects_cmd  # noqa: F401  (registers commands)
    from causalplan.cli import registry_cmd as _registry_cmd  # noqa: F401
    from causalplan.cli import run_cmd as _run_cmd  # noqa: F401
    from causalplan.cli import status_cmd as _status_cmd  # noqa: F401
    from causalplan.cli.application import app
    from causalplan.cli.data_cmd import register as _register_data
    from causalplan.cli.experiment_cmd import register as _register_experiment
    from causalplan.cli.plugins_cmd import register as _register_plugins

    groups = {group.name for group in app.registered_groups}
    if "experiment" not in groups:
        _register_experiment(app)
    if "data" not in groups:
        _register_data(app)
    if "plugins" not in groups:
        _register_plugins(app)
    return app


def __getattr__(name: str) -> Any:
    if name == "app":
        app = _app()
        globals()["app"] = app
        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["app"]
