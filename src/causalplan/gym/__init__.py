"""Gymnasium environments for the two POMDPs; ``import causalplan.gym`` registers them.

``gymnasium.make("causalplan/Troubleshooting-v0", object="bicycle", fault=None, reward="paper")`` and
``gymnasium.make("causalplan/Assembly-v0", object="wall_lamp", reward="basu")``; ``object`` is a catalogue
name or the path of an object file; ``causal_model`` (for the planners that use one) a causal-model spec as
on the command line (``expert``, ``none``, ``crowd#K``, ``FILE:LINE``...; see :mod:`causalplan.objects.sources`)
or a :class:`~causalplan.objects.CausalModel`. Spaces, info and rewards are
described in :mod:`causalplan.gym.env`; :func:`play` and :class:`PlannerAgent` let the project's planners
act in them. Needs the ``gym`` extra: ``pip install 'causalplan[gym]'``.
"""

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError("causalplan.gym needs gymnasium; install it with pip install 'causalplan[gym]'") from exc

from causalplan.gym.agent import PlannerAgent, play
from causalplan.gym.env import LAST_FAILURE, LAST_NONE, LAST_SUCCESS, REWARDS, AssemblyEnv, CausalplanEnv, TroubleshootingEnv

#: The registered ids and their entry points.
ENV_IDS = {
    "causalplan/Assembly-v0": "causalplan.gym.env:AssemblyEnv",
    "causalplan/Troubleshooting-v0": "causalplan.gym.env:TroubleshootingEnv",
}

for _id, _entry_point in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry_point)

__all__ = [
    "ENV_IDS",
    "LAST_FAILURE",
    "LAST_NONE",
    "LAST_SUCCESS",
    "REWARDS",
    "AssemblyEnv",
    "CausalplanEnv",
    "PlannerAgent",
    "TroubleshootingEnv",
    "play",
]
