"""Command-line interface: ``causalplan objects | show | references | planners | backends | run | elicit | experiment |
report | failures | status | assist | serve``."""

from causalplan.cli import assist_cmd as _assist_cmd  # noqa: F401
from causalplan.cli import elicit_cmd as _elicit_cmd  # noqa: F401
from causalplan.cli import failures_cmd as _failures_cmd  # noqa: F401
from causalplan.cli import objects_cmd as _objects_cmd  # noqa: F401  (registers commands)
from causalplan.cli import registry_cmd as _registry_cmd  # noqa: F401
from causalplan.cli import run_cmd as _run_cmd  # noqa: F401
from causalplan.cli import status_cmd as _status_cmd  # noqa: F401
from causalplan.cli.app import app
from causalplan.cli.experiment_cmd import register as _register_experiment

_register_experiment(app)

__all__ = ["app"]
