"""What the on-line learners' benchmarks share: one seeded run of an rl101 learner evaluated
by its greedy policy every so many steps, and the record of such a run."""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from rl101 import ac


def greedy_mean(env_id: str, act, seed: int, n: int = 10) -> float:
    """Mean undiscounted return of ``n`` greedy episodes of ``act`` on a fresh ``env_id``."""
    return float(ac.evaluate(gym.make(env_id), act, n_episodes=n, seed=seed).mean())


def record(scores: list[tuple[int, float]], seconds: float, cpu: float,
           threshold: float) -> dict:
    """A run's record from its evaluations (step, greedy mean): the first step at which the
    greedy mean reached ``threshold`` (None if never), the final mean, the times."""
    first = next((s for s, v in scores if v >= threshold), None)
    return {"steps": first, "final": scores[-1][1], "scores": scores, "seconds": seconds,
            "cpu": cpu}


def run_seed(learner: Callable, env_id: str, seed: int, budget: int, eval_every: int,
             threshold: float, **kwargs) -> dict:
    """One seed of ``learner`` (:func:`rl101.ac.ppo`, :func:`rl101.ac.sac`, ...) on
    ``env_id``: ``rng`` from ``np.random.SeedSequence(seed)``, evaluated every ``eval_every``
    steps and at the end on episodes seeded ``10_000 + seed``; wall and CPU seconds of the
    whole run (evaluations included)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    scores: list[tuple[int, float]] = []

    def check(step, trained):
        scores.append((step, greedy_mean(env_id, trained.act, 10_000 + seed)))
        return scores[-1][1]

    t, c = time.perf_counter(), time.process_time()
    learner(gym.make(env_id), n_steps=budget, rng=rng, callback=check,
            callback_every=eval_every, **kwargs)
    return record(scores, time.perf_counter() - t, time.process_time() - c, threshold)
