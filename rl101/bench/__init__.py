"""Benchmark scripts: each prints one table of ratios measured in the same run.

    python -m rl101.bench            value iteration: rl101 vs pymdptoolbox vs a bare mat-vec
                                     (the same as ``python -m rl101.bench.vi``)
    python -m rl101.bench.control    tabular control: Q-learning steps per second
    python -m rl101.bench.tiles      tile coding: features per second vs a tiles3-style
                                     Python coder; Mountain Car steps per episode
    python -m rl101.bench.pg         REINFORCE on CartPole-v1, with and without a learned
                                     baseline: episodes and steps to a 100-episode mean of 475
    python -m rl101.bench.ppo        PPO on CartPole-v1: rl101 vs Stable-Baselines3 (zoo settings),
                                     10 seeds x 100,000 steps; ``--ablation``: the implementation
                                     details switched off one at a time
    python -m rl101.bench.similarity  ``rl101 similarity`` on a synthetic class of 50 to 500
                                     students x 10 cells: pairs compared, seconds
    python -m rl101.bench.sac        SAC on Pendulum-v1: 5 seeds x 20,000 steps, mean greedy return

Benchmarks are instructor/maintainer tools: they are not shipped in the student bundle and
no library module imports them.
"""

from rl101.bench.vi import main

__all__ = ["main"]
