"""How a run does its work: the run's operational options, declared once.

This module imports only the options base (the CLI reads it when it starts). None of them changes what an
episode computes (they are :data:`~causalplan.options.OPERATIONAL`): a run
stopped by one resumes on the same store with another value. ``causalplan experiment run`` makes a flag
of each (``--episode-retries``), its default and help taken from here.
"""

from __future__ import annotations

from pydantic import Field

from causalplan.options import OPERATIONAL, Options


class RunOptions(Options):
    """The operational options of ``experiment run`` (see the module docstring)."""

    episode_retries: int = Field(
        2, ge=0, le=100,
        description="Times an episode is played again when its worker process crashed or its node was lost "
        "(Ray executor); an episode that still fails is reported at the end and the rest of the grid is played.",
        json_schema_extra={OPERATIONAL: True},
    )


#: The defaults, for callers that set none.
DEFAULT_RUN_OPTIONS = RunOptions.model_validate({})
