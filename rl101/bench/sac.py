"""SAC benchmark: rl101's :func:`rl101.ac.sac` on Pendulum-v1.

Run ``python -m rl101.bench.sac`` (``--seeds 5``; ``--budget 20000`` environment steps;
``--hidden 256``). For each seed ``i``: :func:`~rl101.ac.sac` with its defaults (RL
Baselines3 Zoo's SAC settings for Pendulum-v1: learning rate 1e-3, 256 x 256 networks, batch
256, tau 0.005, automatic temperature, 100 random steps first), ``rng`` from
``np.random.SeedSequence(i)``; evaluated at the end (and every ``--eval-every`` steps) by the
mean undiscounted return of 10 greedy episodes (the squashed mean action) on a separate
Pendulum-v1 seeded ``10_000 + i``. A run **succeeds** when the final mean is >= -200. Times:
CPU time of the process (one torch thread) and wall time.
"""

from __future__ import annotations

import argparse

import numpy as np

from rl101 import ac
from rl101.bench._runs import run_seed

__all__ = ["main", "run_rl101"]

THRESHOLD = -200.0


def run_rl101(seed: int, budget: int, eval_every: int, **kwargs) -> dict:
    """One seed of rl101's SAC: the evaluations (step, greedy mean) and the seconds."""
    return run_seed(ac.sac, "Pendulum-v1", seed, budget, eval_every, THRESHOLD, **kwargs)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=20_000)
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--hidden", type=int, default=256)
    args = parser.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    runs = []
    for seed in seeds:
        r = run_rl101(seed, args.budget, args.eval_every, hidden=args.hidden)
        runs.append(r)
        print(f"  seed {seed} greedy means " + " ".join(f"{s // 1000}k:{v:.0f}"
                                                        for s, v in r["scores"])
              + f"  {r['seconds']:6.1f} s wall, {r['cpu']:6.1f} s CPU", flush=True)
    ok = sum(r["final"] >= THRESHOLD for r in runs)
    print(f"\nSAC on Pendulum-v1 ({args.hidden} x {args.hidden}): success = greedy mean return "
          f"of 10 episodes >= {THRESHOLD:g} after {args.budget:,} steps, seeds "
          f"{seeds.start}..{seeds.stop - 1}")
    print(f"successes {ok}/{len(runs)}; final means "
          + " ".join(f"{r['final']:.0f}" for r in runs)
          + f"; median CPU {np.median([r['cpu'] for r in runs]):.1f} s, max "
          f"{max(r['cpu'] for r in runs):.1f} s; median wall "
          f"{np.median([r['seconds'] for r in runs]):.1f} s")


if __name__ == "__main__":
    main()
