"""Plumbing shared by the model-free learners (:mod:`rl101.td`, :mod:`rl101.control`,
:mod:`rl101.traces`): argument checks, environments that change between episodes, a fast stream
of uniform draws, policy samplers and the per-episode history.

Nothing here is public API; the learners' docstrings describe the behaviour.
"""

from __future__ import annotations

import math
import weakref
from bisect import bisect_right
from collections.abc import Callable, Iterator

import gymnasium as gym
import numpy as np

from rl101.mdp import as_policy_matrix, check_deterministic
from rl101.schedules import Schedule, as_schedule

#: One row per episode: the undiscounted return, the number of steps, and whether the
#: episode ended in a terminal state (``False``: truncated by a time limit or ``max_steps``).
HISTORY_DTYPE = np.dtype([("return", np.float64), ("length", np.int64), ("terminated", bool)])

#: Safety net on the length of an episode when neither ``max_steps`` nor the environment
#: (a ``TimeLimit`` wrapper) cuts it.
DEFAULT_MAX_STEPS = 100_000

_UNIFORM_BLOCK = 4096


# -- argument checks ------------------------------------------------------------------------
def check_rng(rng, who: str) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"{who} needs rng, a numpy.random.Generator (np.random.default_rng(seed)); "
            f"got {type(rng).__name__}"
        )
    return rng


def check_count(n, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"{name} must be a positive integer; got {n!r}")
    return int(n)


def check_unit(value, name: str) -> float:
    """A number in [0, 1] (gamma, lam)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number in [0, 1]; got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in [0, 1]; got {value!r}") from None
    if not 0.0 <= v <= 1.0:  # NaN fails too
        raise ValueError(f"{name} must lie in [0, 1]; got {v}")
    return v


def check_max_steps(max_steps) -> int:
    if max_steps is None:
        return DEFAULT_MAX_STEPS
    return check_count(max_steps, "max_steps")


def alpha_schedule(alpha) -> Schedule:
    return as_schedule(alpha, name="alpha", low=0.0, high=1.0)


def epsilon_schedule(epsilon) -> Schedule:
    return as_schedule(epsilon, name="epsilon", low=0.0, high=1.0)


def temperature_schedule(temperature) -> Schedule:
    return as_schedule(temperature, name="temperature", low=0.0, high=math.inf, low_open=True)


def check_kind(value: str, allowed: tuple[str, ...], name: str) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}; got {value!r}")
    return value


# -- environments ---------------------------------------------------------------------------
def control_setup(who: str, env, *, n_episodes, gamma, alpha, epsilon, rng, max_steps,
                  exploration, temperature, callback, explorations: tuple[str, ...]):
    """The argument checks shared by every TD control learner (Q-learning, SARSA, their
    lambda versions). Returns ``(rng, n_episodes, gamma, alpha_schedule, exploration,
    exploration_schedule, step_cap, env_source)``."""
    rng = check_rng(rng, who)
    n_episodes = check_count(n_episodes, "n_episodes")
    gamma = check_unit(gamma, "gamma")
    alpha_s = alpha_schedule(alpha)
    exploration = check_kind(exploration, explorations, "exploration")
    x_s = (epsilon_schedule(epsilon) if exploration == "epsilon"
           else temperature_schedule(temperature))
    cap = check_max_steps(max_steps)
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be callable; got {callback!r}")
    return rng, n_episodes, gamma, alpha_s, exploration, x_s, cap, EnvSource(env, who)


def _discrete_n(space, what: str, who: str) -> int:
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(
            f"{who} is tabular: it needs Discrete observation and action spaces; the "
            f"{what} space is {space}"
        )
    if int(space.start) != 0:
        raise ValueError(f"{who} needs the {what} space to start at 0; got {space}")
    return int(space.n)


class EnvSource:
    """The environment of each episode: one env, or a factory ``episode -> env``.

    Remembers which env objects it has already reset, so that the first reset of each is
    seeded with ``int(rng.integers(2**31))`` and the later ones continue its own stream.
    """

    def __init__(self, env, who: str) -> None:
        self.who = who
        if isinstance(env, gym.Env):
            self.factory: Callable[[int], gym.Env] | None = None
            first = env
        elif callable(env):
            self.factory = env
            first = env(0)
        else:
            raise ValueError(
                f"{who} needs a gymnasium.Env or a callable episode -> env; got "
                f"{type(env).__name__}"
            )
        self.n_states, self.n_actions = self._spaces(first)
        self.first = first
        # the env objects already reset once; weak, so that a factory making a new env every
        # episode neither keeps them all alive nor has a new one mistaken for a dead one
        self._seeded: weakref.WeakSet = weakref.WeakSet()

    def _spaces(self, env) -> tuple[int, int]:
        if not isinstance(env, gym.Env):
            raise ValueError(
                f"the environment factory given to {self.who} returned "
                f"{type(env).__name__}, not a gymnasium.Env"
            )
        return (_discrete_n(env.observation_space, "observation", self.who),
                _discrete_n(env.action_space, "action", self.who))

    def env(self, episode: int) -> gym.Env:
        if self.factory is None:
            return self.first
        env = self.factory(episode)
        if env is not self.first:
            shape = self._spaces(env)
            if shape != (self.n_states, self.n_actions):
                raise ValueError(
                    f"the environment of episode {episode} has {shape[0]} states and "
                    f"{shape[1]} actions; the first had {self.n_states} and {self.n_actions}"
                )
            self.first = env
        return env

    def reset(self, env: gym.Env, rng: np.random.Generator) -> int:
        if env in self._seeded:
            s, _ = env.reset()
        else:
            self._seeded.add(env)
            s, _ = env.reset(seed=int(rng.integers(2**31)))
        return int(s)


# -- randomness -----------------------------------------------------------------------------
def uniform_stream(rng: np.random.Generator, block: int = _UNIFORM_BLOCK) -> Iterator[float]:
    """Uniform draws in [0, 1) as Python floats, drawn from ``rng`` a block at a time (a numpy
    call per draw costs more than the rest of a tabular update)."""
    while True:
        yield from rng.random(block).tolist()


def policy_sampler(policy, n_states: int, n_actions: int, draw: Callable[[], float],
                   rng: np.random.Generator, who: str) -> Callable[[int], int]:
    """``act(s) -> a`` for a policy (S, A), (S,) or a callable ``policy(s, rng) -> a``."""
    if callable(policy) and not isinstance(policy, np.ndarray):
        def act_callable(s: int) -> int:
            a = policy(s, rng)
            if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not (
                0 <= a < n_actions
            ):
                raise ValueError(
                    f"the policy given to {who} returned {a!r} in state {s}; actions are "
                    f"0..{n_actions - 1}"
                )
            return int(a)

        return act_callable
    if np.ndim(policy) == 1:
        pi = check_deterministic(policy, n_states, n_actions).tolist()
        return pi.__getitem__
    matrix = as_policy_matrix(policy, n_states, n_actions)
    cum = np.cumsum(matrix, axis=1)
    cum /= cum[:, -1:]
    rows = cum.tolist()
    deterministic = [int(np.flatnonzero(row == 1.0)[0]) if np.isin(1.0, row) else -1
                     for row in matrix]
    last = n_actions - 1

    def act(s: int) -> int:
        a = deterministic[s]
        if a >= 0:
            return a
        a = bisect_right(rows[s], draw())
        return a if a < last else last

    return act


# -- action selection inside the learners ---------------------------------------------------
def make_chooser(n_actions: int, exploration: str, draw: Callable[[], float]):
    """``choose(row, x) -> a``: epsilon-greedy (``x`` = epsilon) or softmax (``x`` =
    temperature) on a list of action values, greedy ties broken uniformly at random."""
    A = n_actions
    exp = math.exp

    if exploration == "epsilon":
        def choose(row: list[float], eps: float) -> int:
            if eps > 0.0 and draw() < eps:
                return int(draw() * A)
            m = max(row)
            if row.count(m) == 1:
                return row.index(m)
            ties = [i for i, q in enumerate(row) if q == m]
            return ties[int(draw() * len(ties))]

        return choose

    def choose_softmax(row: list[float], tau: float) -> int:
        m = max(row)
        w = [exp((q - m) / tau) for q in row]
        u = draw() * sum(w)
        acc = 0.0
        for i, wi in enumerate(w):
            acc += wi
            if u < acc:
                return i
        return A - 1

    return choose_softmax


def policy_probabilities(row: list[float], x: float, exploration: str) -> list[float]:
    """The behaviour policy's probabilities on a row (for expected SARSA)."""
    A = len(row)
    m = max(row)
    if exploration == "epsilon":
        ties = [q == m for q in row]
        k = sum(ties)
        return [x / A + ((1.0 - x) / k if t else 0.0) for t in ties]
    w = [math.exp((q - m) / x) for q in row]
    total = sum(w)
    return [wi / total for wi in w]


def new_history(n_episodes: int) -> np.ndarray:
    return np.zeros(n_episodes, dtype=HISTORY_DTYPE)


def progress_iter(n: int, progress: bool, desc: str):
    if not progress:
        return range(n)
    from tqdm.auto import tqdm

    return tqdm(range(n), desc=desc, unit="episode", leave=False)


def initial_q(Q0, n_states: int, n_actions: int) -> np.ndarray:
    if Q0 is None:
        return np.zeros((n_states, n_actions))
    if np.ndim(Q0) == 0:
        v = float(Q0)
        if not math.isfinite(v):
            raise ValueError(f"Q0 must be finite; got {Q0}")
        return np.full((n_states, n_actions), v)
    Q = np.array(Q0, dtype=float)
    if Q.shape != (n_states, n_actions):
        raise ValueError(f"Q0 must have shape ({n_states}, {n_actions}); got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q0 contains NaN or infinite entries")
    return Q


def initial_v(V0, n_states: int) -> np.ndarray:
    if V0 is None:
        return np.zeros(n_states)
    if np.ndim(V0) == 0:
        return np.full(n_states, float(V0))
    V = np.array(V0, dtype=float)
    if V.shape != (n_states,):
        raise ValueError(f"V0 must have shape ({n_states},); got {V.shape}")
    if not np.all(np.isfinite(V)):
        raise ValueError("V0 contains NaN or infinite entries")
    return V
