"""The compiled POMCP search (Silver & Veness, 2010) as Basu et al. (2025) ran it (docs/design.md#pomcp).

Everything here works on compact arrays so numba can compile it (``@njit(cache=True)``):

- an attribute is an index ``0 <= i < A`` (A = number of actions, one per attribute);
- a particle is a ``uint8`` row of length A: ``present[i] = 1`` if attribute i is in the
  particle's hidden state (a true connection / a fault). A byte per attribute rather than
  two ``uint64`` words: every simulation copies the particle and builds the list of untried
  actions for its rollout anyway (O(A) either way), and bytes keep the kernel free of
  the signed/unsigned pitfalls of numba's integer arithmetic;
- which attributes were acted on (``visited``) is shared by every particle of a node, so it
  lives beside the particles, not in them.

Step model inside the search (their reward, no discount)::

    visited[a]      ->  r = -10, nothing changes, o = 0
    otherwise       ->  r = -1, visited[a] = 1, left -= present[a]
    left == 0 after the step -> terminal, r += A

with ``left`` the number of present attributes not yet acted on, and the observation o
either ``present[a]`` (``OBS_PRESENT``, the assembly code) or "the step ended the episode"
(``OBS_TERMINAL``, the troubleshooting code, where fixing one of several faults of a
particle is not observable).

Search: each simulation copies a uniformly drawn root particle and descends the tree with
UCB1, ``Q(h, a) + c sqrt(log(N(h) + 1) / N(h, a))`` over the untried actions (unvisited
actions first, ties broken uniformly); the (a, o) child of a Q-node is expanded when the
Q-node has already been visited ``expand_count`` times (at most one new node per
simulation); below the tree a rollout picks uniformly among untried actions until the
particle terminates or the horizon. States reaching depth 1 are stored per child node:
they are the next root belief. All randomness comes from numba's Mersenne Twister, seeded at
the start of every call: ``sample_prior`` and ``update`` call ``np.random``; ``search`` runs the
same generator inline (below) and draws the same numbers.

Speed without changing what is played (tests/golden/pomcp_traces.json): the search's generator is
inlined, ``_select`` screens actions with reciprocal tables before the exact UCB value and stops
computing values once an action of infinite value is found, and the kernels use numpy's error model
(a division does not test its divisor: every divisor here is nonzero).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OBS_PRESENT = 0
OBS_TERMINAL = 1

#: Transform kinds: flip one untried attribute (the authors' LocalMove) or redraw it from the prior.
TRANSFORM_FLIP = 0
TRANSFORM_PRIOR = 1

# ----- the search's random numbers ------------------------------------------------------------------
# numba's ``np.random`` is a Mersenne Twister (MT19937) in thread-local storage: every draw in compiled
# code fetches that state through a function call, and ``randint`` is an out-of-line call that reports
# errors; the search draws a few hundred numbers a simulation (rollouts, ties), and those calls were half
# of its time. So the search runs the same generator itself: ``state[:624]`` are the twister's words,
# seeded as numba's ``np.random.seed`` seeds them (Knuth's initialisation) and twisted as numba twists
# them; each twist also tempers all 624 into ``state[624:]``, so a draw is one load from an index kept in
# a local variable. ``randint(0, n)`` is drawn as numba draws it: the low bits of a word under the
# smallest mask covering n - 1, rejected until below n, and no word at all for n = 1. The numbers are
# those ``np.random.randint`` gives (``tests/planners/test_pomcp_rng.py`` compares them), so the search
# plays what it played with numba's generator. A draw site reads::
#
#     if n > 1:
#         mask = _mask(n)
#         while True:
#             if rix == MT_N:
#                 rix = _mt_refill(state)
#             r = state[MT_N + rix] & mask
#             rix += 1
#             if r < n:
#                 break
#     else:
#         r = 0
MT_N = 624
MT_M = 397
_MT_UPPER = 0x80000000
_MT_LOWER = 0x7FFFFFFF
_MT_MATRIX_A = 0x9908B0DF
_MASK32 = 0xFFFFFFFF


@njit(cache=True)
def mt_seed(state: np.ndarray, seed: int) -> int:
    """``np.random.seed(seed)`` as numba does it, into ``state`` (int64, length 2 * 624); returns the
    index of the next draw (624: the first draw twists)."""
    s = seed & _MASK32
    for pos in range(MT_N):
        state[pos] = s
        s = (1812433253 * (s ^ (s >> 30)) + pos + 1) & _MASK32
    return MT_N


@njit(cache=True)
def _mt_refill(state: np.ndarray) -> int:
    """Twist the 624 words, temper them into ``state[624:]``; returns 0, the index of the next draw."""
    for i in range(MT_N - MT_M):
        y = (state[i] & _MT_UPPER) | (state[i + 1] & _MT_LOWER)
        state[i] = state[i + MT_M] ^ (y >> 1) ^ (-(y & 1) & _MT_MATRIX_A)
    for i in range(MT_N - MT_M, MT_N - 1):
        y = (state[i] & _MT_UPPER) | (state[i + 1] & _MT_LOWER)
        state[i] = state[i + MT_M - MT_N] ^ (y >> 1) ^ (-(y & 1) & _MT_MATRIX_A)
    y = (state[MT_N - 1] & _MT_UPPER) | (state[0] & _MT_LOWER)
    state[MT_N - 1] = state[MT_M - 1] ^ (y >> 1) ^ (-(y & 1) & _MT_MATRIX_A)
    for i in range(MT_N):
        y = state[i]
        y ^= y >> 11
        y ^= (y << 7) & 0x9D2C5680
        y ^= (y << 15) & 0xEFC60000
        y ^= y >> 18
        state[MT_N + i] = y
    return 0


@njit(cache=True, inline="always")
def _mask(n: int) -> int:
    """The smallest all-ones mask covering n - 1 (n - 1 < 2**32)."""
    m = n - 1
    m |= m >> 1
    m |= m >> 2
    m |= m >> 4
    m |= m >> 8
    m |= m >> 16
    return m


@njit(cache=True)
def mt_randint(state: np.ndarray, rix: int, n: int) -> tuple[int, int]:
    """``np.random.randint(0, n)`` as numba draws it (1 <= n <= 2**32): (the number, the next index). The
    search inlines this by hand (see above): calling it, even with numba's ``inline="always"``, made the bicycle
    search 0.77× as fast (``benchmarks/pomcp_speed.py --against``); this copy is the one the tests compare with
    numba's."""
    if n == 1:
        return 0, rix
    mask = _mask(n)
    while True:
        if rix == MT_N:
            rix = _mt_refill(state)
        r = state[MT_N + rix] & mask
        rix += 1
        if r < n:
            return r, rix


@njit(cache=True)
def sample_prior(prior: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n particles drawn attribute by attribute: present[i] ~ Bernoulli(prior[i])."""
    np.random.seed(seed)
    a = prior.shape[0]
    out = np.zeros((n, a), dtype=np.uint8)
    for k in range(n):
        for i in range(a):
            if np.random.random() < prior[i]:
                out[k, i] = 1
    return out


#: Relative error allowed between a UCB value computed from the reciprocal tables and the exact one: a
#: few units in the last place (about 1e-16 each) are possible, 1e-12 is far beyond them.
_SCREEN = 1e-12


@njit(cache=True, error_model="numpy")
def reciprocals(n_max: int) -> np.ndarray:
    """``out[n] = (1 / n, 1 / sqrt(n))`` for 1 <= n <= n_max (row 0 unused): the screening tables of :func:`_select`."""
    out = np.zeros((n_max + 1, 2))
    for n in range(1, n_max + 1):
        out[n, 0] = 1.0 / n
        out[n, 1] = 1.0 / math.sqrt(n)
    return out


@njit(cache=True, error_model="numpy")
def _select(
    node: int,
    visited: np.ndarray,
    n_count: np.ndarray,
    q_count: np.ndarray,
    q_total: np.ndarray,
    n_actions: int,
    exploration: float,
    ucb: bool,
    recip: np.ndarray,
    state: np.ndarray,
    rix: int,
) -> tuple[int, int]:
    """GreedyUCB: argmax over untried a of Q(h, a) (+ the UCB1 bonus); uniform among ties, by reservoir
    sampling in action order (the k-th tie replaces the best so far with probability 1/k).

    An untried action never simulated has Q = 0 and, with the bonus, +inf: after the first such action no
    finite value can win or tie, so the rest of the scan computes no value, only counts the other
    never-simulated ones.
    Before the exact value (two divisions and a square root) an action is screened with the reciprocal
    tables (multiplications): when even that estimate plus a bound on its error stays below the best so
    far, the exact value cannot win or tie either, and it is skipped. The choice and the random draws are
    those of comparing every exact value. Ties draw from the search's generator (``state``, next index
    ``rix``); returns (the action, the next index).
    """
    log_n = math.log(n_count[node] + 1.0)
    root_log_n = math.sqrt(log_n)
    base = node * n_actions
    best = -1
    best_q = -np.inf
    ties = 0
    a = 0
    while a < n_actions:
        if not visited[a]:
            n = q_count[base + a]
            if n == 0:
                q = np.inf if ucb else 0.0
            elif best_q == np.inf:  # a never-simulated action came before: no finite value wins or ties
                a += 1
                continue
            else:
                total = q_total[base + a]
                if ucb:
                    mean = total * recip[n, 0]
                    bonus = exploration * root_log_n * recip[n, 1]
                    estimate = mean + bonus
                    if estimate + (abs(mean) + bonus) * _SCREEN < best_q:
                        a += 1
                        continue
                    q = total / n + exploration * math.sqrt(log_n / n)
                else:
                    q = total / n
            if q > best_q:
                best_q = q
                best = a
                ties = 1
            elif q == best_q:
                ties += 1
                mask = _mask(ties)
                while True:
                    if rix == MT_N:
                        rix = _mt_refill(state)
                    r = state[MT_N + rix] & mask
                    rix += 1
                    if r < ties:
                        break
                if r == 0:
                    best = a
        a += 1
    return best, rix


@njit(cache=True)
def _rollout(
    present: np.ndarray,
    visited: np.ndarray,
    left: int,
    depth: int,
    horizon: int,
    n_actions: int,
    untried: np.ndarray,
    state: np.ndarray,
    rix: int,
) -> tuple[float, int]:
    """Uniform over untried actions until the particle terminates or depth reaches the horizon; returns
    (the return, the next index of the search's generator)."""
    m = 0
    for a in range(n_actions):
        if not visited[a]:
            untried[m] = a
            m += 1
    total = 0.0
    steps = 0
    while steps + depth < horizon and m > 0:
        j = 0
        if m > 1:
            mask = _mask(m)
            while True:
                if rix == MT_N:
                    rix = _mt_refill(state)
                j = state[MT_N + rix] & mask
                rix += 1
                if j < m:
                    break
        a = untried[j]
        m -= 1
        untried[j] = untried[m]
        visited[a] = 1
        steps += 1
        if present[a]:
            left -= 1
        if left == 0:
            total += n_actions - 1.0
            return total, rix
        total -= 1.0
    return total, rix


@njit(cache=True, error_model="numpy")
def search(
    particles: np.ndarray,
    n_particles: int,
    root_visited: np.ndarray,
    n_simulations: int,
    exploration: float,
    horizon: int,
    expand_count: int,
    obs_mode: int,
    seed: int,
    n_count: np.ndarray,
    q_count: np.ndarray,
    q_total: np.ndarray,
    child: np.ndarray,
    d1_node: np.ndarray,
    d1_states: np.ndarray,
) -> tuple[int, int, int]:
    """Run ``n_simulations`` simulations from a fresh root; return (best action, nodes, depth-1 states).

    The tree arrays are work buffers sized for ``n_simulations + 1`` nodes:
    ``n_count[node]`` = N(h), ``q_count/q_total[node * A + a]`` = N(h, a) and the sum of
    returns, ``child[(node * A + a) * 2 + o]`` = the node of history h a o (-1 if none).
    Root is node 0. Every state that reaches a depth-1 node is appended to ``d1_states``
    with its node in ``d1_node`` (the first return value counts them).
    """
    state = np.empty(2 * MT_N, dtype=np.int64)
    rix = mt_seed(state, seed)
    recip = reciprocals(n_simulations)
    n_actions = root_visited.shape[0]
    # root node
    n_count[0] = 0
    for a in range(n_actions):
        q_count[a] = 0
        q_total[a] = 0.0
        child[2 * a] = -1
        child[2 * a + 1] = -1
    n_nodes = 1
    n_d1 = 0
    present = np.empty(n_actions, dtype=np.uint8)
    visited = np.empty(n_actions, dtype=np.uint8)
    untried = np.empty(n_actions, dtype=np.int64)
    path_node = np.empty(n_actions + 2, dtype=np.int64)
    path_q = np.empty(n_actions + 2, dtype=np.int64)
    path_r = np.empty(n_actions + 2, dtype=np.float64)
    for _ in range(n_simulations):
        k = 0
        if n_particles > 1:
            mask = _mask(n_particles)
            while True:
                if rix == MT_N:
                    rix = _mt_refill(state)
                k = state[MT_N + rix] & mask
                rix += 1
                if k < n_particles:
                    break
        left = 0
        for i in range(n_actions):
            present[i] = particles[k, i]
            visited[i] = root_visited[i]
            if present[i] and not visited[i]:
                left += 1
        node = 0
        depth = 0
        n_path = 0
        delayed = 0.0
        while True:
            if depth >= horizon:
                break
            a, rix = _select(node, visited, n_count, q_count, q_total, n_actions, exploration, True, recip, state, rix)
            if a < 0:  # nothing left to try (cannot happen before termination)
                break
            if depth == 1:
                d1_node[n_d1] = node
                for i in range(n_actions):
                    d1_states[n_d1, i] = present[i]
                n_d1 += 1
            # step
            if visited[a]:
                r = -10.0
                o = 0
            else:
                r = -1.0
                visited[a] = 1
                o = 1 if present[a] else 0
                if present[a]:
                    left -= 1
            terminal = left == 0
            if terminal:
                r += n_actions
            if obs_mode == OBS_TERMINAL:
                o = 1 if terminal else 0
            qi = node * n_actions + a
            path_node[n_path] = node
            path_q[n_path] = qi
            path_r[n_path] = r
            n_path += 1
            ci = qi * 2 + o
            nxt = child[ci]
            if nxt < 0 and not terminal and q_count[qi] >= expand_count:
                nxt = n_nodes
                n_nodes += 1
                child[ci] = nxt
                n_count[nxt] = 0
                base = nxt * n_actions
                for b in range(n_actions):
                    q_count[base + b] = 0
                    q_total[base + b] = 0.0
                    child[2 * (base + b)] = -1
                    child[2 * (base + b) + 1] = -1
            if terminal:
                break
            depth += 1
            if nxt >= 0:
                node = nxt
                continue
            delayed, rix = _rollout(present, visited, left, depth, horizon, n_actions, untried, state, rix)
            break
        total = delayed
        for j in range(n_path - 1, -1, -1):
            total += path_r[j]
            q_count[path_q[j]] += 1
            q_total[path_q[j]] += total
            n_count[path_node[j]] += 1
    best, rix = _select(0, root_visited, n_count, q_count, q_total, n_actions, exploration, False, recip, state, rix)
    return best, n_nodes, n_d1


@njit(cache=True)
def update(
    particles: np.ndarray,
    n_particles: int,
    root_visited: np.ndarray,
    action: int,
    observation: int,
    child_node: int,
    d1_node: np.ndarray,
    d1_states: np.ndarray,
    n_d1: int,
    n_transforms: int,
    max_attempts: int,
    transform_kind: int,
    prior: np.ndarray,
    success: np.ndarray,
    failure: np.ndarray,
    check_failures: bool,
    seed: int,
    out: np.ndarray,
) -> tuple[int, int, int]:
    """The next root belief after the real action a and observation o.

    ``out`` receives the states stored at child (a, o) (``child_node``; -1 if it was never
    expanded), then up to ``n_transforms`` transforms, made in at most ``max_attempts``
    attempts: a uniformly drawn particle of the old root belief, a applied to it, then one
    untried attribute picked uniformly (the authors' LocalMove tries A random indices and
    gives up if none is untried) is flipped (``TRANSFORM_FLIP``) or redrawn from its prior
    (``TRANSFORM_PRIOR``). A transform is kept iff every attribute observed successful
    (``success``, which includes a if o = 1) is present in it, and, if ``check_failures``,
    every attribute observed failing is absent. Returns (particles, from the tree, transforms).
    """
    np.random.seed(seed)
    n_actions = root_visited.shape[0]
    n = 0
    if child_node >= 0:
        for k in range(n_d1):
            if d1_node[k] == child_node:
                for i in range(n_actions):
                    out[n, i] = d1_states[k, i]
                n += 1
    from_tree = n
    added = 0
    attempts = 0
    state = np.empty(n_actions, dtype=np.uint8)
    while added < n_transforms and attempts < max_attempts and n_particles > 0:
        attempts += 1
        k = np.random.randint(0, n_particles)
        for i in range(n_actions):
            state[i] = particles[k, i]
        # LocalMove: find an untried attribute (a is now tried)
        picked = -1
        for _ in range(n_actions):
            j = np.random.randint(0, n_actions)
            if j != action and not root_visited[j]:
                picked = j
                break
        if picked < 0:
            continue
        if transform_kind == TRANSFORM_FLIP:
            state[picked] = 1 - state[picked]
        else:
            state[picked] = 1 if np.random.random() < prior[picked] else 0
        ok = True
        for i in range(n_actions):
            if success[i] and not state[i]:
                ok = False
                break
            if check_failures and failure[i] and state[i]:
                ok = False
                break
        if ok:
            for i in range(n_actions):
                out[n, i] = state[i]
            n += 1
            added += 1
    return n, from_tree, added
