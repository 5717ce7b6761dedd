"""POMCP planners (Silver & Veness, 2010) as Basu et al. (2025) used them: ``pomcp`` and ``pomcp+hcm``.

Belief. The root belief is a set of particles, each a full hidden state: for every
attribute a bit "present" (a true connection / a fault; a particle may hold several or
none). At the start there are as many particles as simulations per step, sampled attribute
by attribute from the prior

    P(present(att)) = α if att ∈ HCM else 1 − α      (``pomcp+hcm``, α = 0.9)
    P(present(att)) = 0.5                             (``pomcp``)

Search. ``simulations`` simulations per real step with UCB1 (exploration constant c = 1),
one node expansion per simulation, uniform rollouts over untried actions, no discount, the
Basu et al. step reward (−1 a step, −10 a repeat, +A on termination) — see
:mod:`._kernel`. The real action is the root action of highest mean return.

Update. After the real action a and observation o the new root belief is the particles
stored at the (a, o) child plus ``transforms`` (default simulations / 16) local moves of
old root particles.

Modes
    ``faithful`` (default) reproduces the authors' C++: flip transforms, kept if they
    agree with every successful observation. For troubleshooting their code's search
    observes only whether a step ended the episode (so a particle with several faults
    does not see one of them fixed, and no observation before the end is a success: no
    transform is rejected); for assembly it observes success. One published version of
    their assembly code checks failures too (``check="all"``); checking successes only
    (docs/design.md#pomcp-modes) matches their assembly numbers a little better.
    ``corrected``: the search observes success for both tasks, transforms redraw one
    untried attribute from the prior and are checked against every observation.

``observation`` and ``check`` override the mode's choice ("auto" keeps it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from causalplan.objects.attribute import Task
from causalplan.planners.base import Decision
from causalplan.planners.evolve import evolved_prior
from causalplan.planners.options import POMCPHCMOptions, POMCPOptions
from causalplan.planners.pomcp import _kernel
from causalplan.planners.record import POMCPLog, Step
from causalplan.pomdp.belief import Prior
from causalplan.pomdp.belief import prior as belief_prior
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.reward import StepKind

SEED_BOUND = 2**32  # numba seeds its Mersenne Twister with a 32-bit integer


def prior_probabilities(problem: Problem, prior: str, alpha: float, evolve_weight: float | None = None) -> np.ndarray:
    """P(present(att)) for every attribute in ``problem.attributes`` order (:func:`belief.prior`; with
    ``evolve_weight`` and an evolved causal model, its posterior means: :mod:`causalplan.planners.evolve`)."""
    if evolve_weight is not None and prior == "hcm":
        evolved = evolved_prior(problem, alpha, evolve_weight)
        if evolved is not None:
            return np.array([evolved[a] for a in problem.attributes])
    return np.array(list(belief_prior(problem.attributes, problem.hcm_attributes(), prior, alpha).values()))


@dataclass(frozen=True)
class Resolved:
    """The per-task choices a mode makes (see the module docstring)."""

    observation: str  # present | terminal
    check: str  # successes | all
    transform: str  # flip | prior


def resolve(mode: str, task: Task, observation: str = "auto", check: str = "auto") -> Resolved:
    if mode == "faithful":
        obs = "terminal" if task is Task.TROUBLESHOOTING else "present"
        chk = "successes"
        kind = "flip"
    else:
        obs, chk, kind = "present", "all", "prior"
    return Resolved(
        observation=obs if observation == "auto" else observation,
        check=chk if check == "auto" else check,
        transform=kind,
    )


class POMCPPolicy:
    """One episode of POMCP: the root particles, the tree buffers, the observations so far."""

    def __init__(self, planner: POMCPPlanner, problem: Problem, rng: np.random.Generator):
        self.planner = planner
        self.problem = problem
        self.rng = rng
        self.resolved = resolve(planner.mode, problem.task, planner.observation, planner.check)
        self.obs_mode = _kernel.OBS_TERMINAL if self.resolved.observation == "terminal" else _kernel.OBS_PRESENT
        a = problem.n_actions
        sims = planner.simulations
        self.prior = prior_probabilities(problem, planner.prior, planner.alpha, planner.evolve_weight if planner.evolve else None)
        n_start = planner.start_particles or sims
        self.particles = _kernel.sample_prior(self.prior, n_start, self._seed())
        self.n_particles = n_start
        self.visited = np.zeros(a, dtype=np.uint8)
        self.success = np.zeros(a, dtype=np.uint8)
        self.failure = np.zeros(a, dtype=np.uint8)
        nodes = sims + 2
        self.n_count = np.zeros(nodes, dtype=np.int64)
        self.q_count = np.zeros(nodes * a, dtype=np.int32)
        self.q_total = np.zeros(nodes * a, dtype=np.float64)
        self.child = np.full(nodes * a * 2, -1, dtype=np.int32)
        self.d1_node = np.zeros(sims, dtype=np.int64)
        self.d1_states = np.zeros((sims, a), dtype=np.uint8)
        self.n_d1 = 0
        self.searched = False
        self.out_of_particles = False
        self.last_transforms = 0
        self.last_from_tree = 0

    def _seed(self) -> int:
        return int(self.rng.integers(SEED_BOUND))

    # ----- Policy protocol --------------------------------------------------------
    def decide(self, history: Sequence[Step]) -> Decision:
        p = self.problem
        if self.out_of_particles:  # as their experiment loop: finish with uniform untried actions
            untried = np.flatnonzero(self.visited == 0)
            a = int(untried[int(self.rng.integers(len(untried)))])
            self.searched = False
            return Decision(p.action_for(p.attributes[a]), POMCPLog(particles=0, random=True))
        best, n_nodes, n_d1 = _kernel.search(
            self.particles,
            self.n_particles,
            self.visited,
            self.planner.simulations,
            self.planner.exploration,
            self.planner.horizon,
            self.planner.expand_count,
            self.obs_mode,
            self._seed(),
            self.n_count,
            self.q_count,
            self.q_total,
            self.child,
            self.d1_node,
            self.d1_states,
        )
        self.n_d1 = int(n_d1)
        self.searched = True
        n = int(self.q_count[best])
        info = POMCPLog(
            value=round(float(self.q_total[best] / n), 4) if n else 0.0,
            visits=n,
            particles=int(self.n_particles),
            nodes=int(n_nodes),
        )
        return Decision(p.action_for(p.attributes[int(best)]), info)

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        attr = decision.action.attribute
        if attr is None or attr not in self.problem.attribute_index or outcome.kind != StepKind.NEW:
            return  # a wasted step leaves the belief unchanged (POMCP never takes one)
        a = self.problem.attribute_index[attr]
        if outcome.done:
            self.visited[a] = 1
            return
        if self.resolved.observation == "terminal":
            o = 1 if outcome.terminal else 0
        else:
            o = 1 if outcome.observation else 0
        if outcome.observation:
            self.success[a] = 1
        else:
            self.failure[a] = 1
        if self.out_of_particles or not self.searched:
            self.visited[a] = 1
            return
        child_node = int(self.child[a * 2 + o])
        n_t = self.planner.n_transforms
        out = np.empty((self.n_d1 + n_t, self.problem.n_actions), dtype=np.uint8)
        # the search's observations: in "terminal" mode none is a success before the end
        success = self.success if self.obs_mode == _kernel.OBS_PRESENT else np.zeros_like(self.success)
        kind = _kernel.TRANSFORM_FLIP if self.resolved.transform == "flip" else _kernel.TRANSFORM_PRIOR
        n, from_tree, added = _kernel.update(
            self.particles,
            self.n_particles,
            self.visited,
            a,
            o,
            child_node,
            self.d1_node,
            self.d1_states,
            self.n_d1,
            n_t,
            n_t * self.planner.transform_attempts,
            kind,
            self.prior,
            success,
            self.failure,
            self.resolved.check == "all",
            self._seed(),
            out,
        )
        self.visited[a] = 1
        self.last_from_tree, self.last_transforms = int(from_tree), int(added)
        if n == 0:
            self.out_of_particles = True
            self.n_particles = 0
            return
        self.particles = out
        self.n_particles = int(n)


class POMCPPlanner:
    """POMCP with the uninformative (``prior="none"``) or the HCM prior (``prior="hcm"``).

    Options: :class:`~causalplan.planners.options.POMCPOptions`; ``prior`` and ``name`` are
    the registered planner's (``pomcp``: none, ``pomcp+hcm``: hcm), not options.
    """

    def __init__(self, prior: Prior = "none", name: str = "pomcp", **options: Any) -> None:
        self.prior: Prior = prior
        self.name = name
        o = (POMCPHCMOptions if prior == "hcm" else POMCPOptions).validated(f"planner {name}", options)
        self.evolve: bool = bool(getattr(o, "evolve", False))
        self.evolve_weight: float = float(getattr(o, "evolve_weight", 2.0))
        self.alpha: float = o.alpha
        self.simulations: int = o.simulations
        self.exploration: float = o.exploration
        self.transforms: int | None = o.transforms  # None: simulations // 16
        self.transform_attempts: int = o.transform_attempts
        self.horizon: int = o.horizon
        self.expand_count: int = o.expand_count
        self.start_particles: int | None = o.start_particles  # None: simulations
        self.mode: str = o.mode
        self.observation: str = o.observation
        self.check: str = o.check

    @property
    def n_transforms(self) -> int:
        return self.transforms if self.transforms is not None else max(1, self.simulations // 16)

    def start(self, problem: Problem, rng: np.random.Generator) -> POMCPPolicy:
        return POMCPPolicy(self, problem, rng)

    def settings(self) -> dict[str, Any]:
        return {
            "prior": self.prior,
            "alpha": self.alpha,
            "simulations": self.simulations,
            "exploration": self.exploration,
            "transforms": self.n_transforms,
            "transform_attempts": self.transform_attempts,
            "horizon": self.horizon,
            "expand_count": self.expand_count,
            "start_particles": self.start_particles or self.simulations,
            "mode": self.mode,
            "observation": self.observation,
            "check": self.check,
            **({"evolve": True, "evolve_weight": self.evolve_weight} if self.evolve else {}),
        }


#: The compiled kernels (``@njit(cache=True)``: numba keeps them on disk, beside the module or in NUMBA_CACHE_DIR).
KERNELS: tuple[Any, ...] = (_kernel.sample_prior, _kernel.search, _kernel.update)


def kernels_cached() -> bool:
    """Whether numba's on-disk cache holds every kernel for this source (False if that cannot be told)."""
    try:
        return all(len(k._cache._cache_file._load_index()) > 0 for k in KERNELS)
    except Exception:  # numba's cache internals: unknown to this numba version, say not
        return False


def warm_kernels() -> None:
    """Fill numba's on-disk cache, compiling the kernels (about 6 s of CPU here) if it does not hold them yet: the
    local executor calls this once before it starts worker processes, which then load the kernels from the cache
    (a fraction of a second each) instead of each compiling them at the same time. Nothing when the cache is warm."""
    if kernels_cached():
        return
    from causalplan.objects import load_object
    from causalplan.planners.run import run_episode
    from causalplan.pomdp import make_problems

    problem = make_problems(load_object("wall_lamp"), Task.TROUBLESHOOTING)[0]
    run_episode(problem, POMCPPlanner(prior="hcm", name="pomcp+hcm", simulations=16), seed=0)


def pomcp_planner(**options: Any) -> POMCPPlanner:
    """``pomcp``: the uninformative prior, 0.5 for every attribute."""
    return POMCPPlanner(prior="none", name="pomcp", **options)


def pomcp_hcm_planner(**options: Any) -> POMCPPlanner:
    """``pomcp+hcm``: the α prior from ``problem.causal_model`` (α = 0.9 by default)."""
    return POMCPPlanner(prior="hcm", name="pomcp+hcm", **options)
