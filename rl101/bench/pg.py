"""REINFORCE benchmark: rl101's :func:`rl101.pg.reinforce` on CartPole-v1, with and without a
learned baseline.

Run ``python -m rl101.bench.pg`` (``--seeds 10``; ``--budget 200000`` environment steps;
``--no-baseline-seeds 3`` runs without a baseline for contrast; ``--baseline-only``). For each
seed ``i`` (``rng`` from ``np.random.SeedSequence(i)``), :func:`~rl101.pg.reinforce` with its
defaults (64 x 64 MLP policy, Adam 1e-3, one update per episode, gamma 0.99, no gamma^t, value
baseline with Adam 3e-3, returns of truncated episodes completed by the baseline) trains until
the mean return of its last 100 training episodes reaches 475 (CartPole-v1's "solved") or the
budget runs out. The table gives the successes, the episodes and steps to 475 of each seed, and
the time per seed: CPU time of the process (one torch thread) and wall time (which a shared,
loaded machine inflates).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

from rl101 import pg

__all__ = ["main", "run"]

THRESHOLD = 475.0
WINDOW = 100


def run(seed: int, budget: int, *, baseline: bool = True, **kwargs) -> dict:
    """One seed; returns episodes and steps to a 100-episode mean of 475 (None if never)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))

    def solved(k, trained):
        r = trained.history["return"]
        if len(r) >= WINDOW and r[-WINDOW:].mean() >= THRESHOLD:
            return StopIteration
        return None

    t, c = time.perf_counter(), time.process_time()
    trained = pg.reinforce(gym.make("CartPole-v1"), n_episodes=10**6, rng=rng,
                           baseline=baseline, max_steps=budget, callback=solved, **kwargs)
    h = trained.history
    ok = len(h) >= WINDOW and h["return"][-WINDOW:].mean() >= THRESHOLD
    return {"episodes": len(h) if ok else None, "steps": int(h["step"][-1]) if ok else None,
            "final": float(h["return"][-WINDOW:].mean()) if len(h) else float("nan"),
            "seconds": time.perf_counter() - t, "cpu": time.process_time() - c}


def _fmt(runs, key) -> str:
    return " ".join("-" if r[key] is None else (f"{r[key] // 1000}k" if key == "steps"
                                                 else str(r[key])) for r in runs)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=200_000)
    parser.add_argument("--no-baseline-seeds", type=int, default=3)
    parser.add_argument("--baseline-only", action="store_true")
    args = parser.parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    plan = [("baseline", True, seeds)]
    if not args.baseline_only and args.no_baseline_seeds:
        plan.append(("no baseline", False, seeds[: args.no_baseline_seeds]))
    results = {}
    for name, base, ss in plan:
        results[name] = []
        for seed in ss:
            r = run(seed, args.budget, baseline=base)
            results[name].append(r)
            print(f"  seed {seed} {name:12s} episodes to 475: "
                  f"{r['episodes'] if r['episodes'] is not None else 'never':>6} steps: "
                  f"{r['steps'] if r['steps'] is not None else 'never':>7} last-100 mean "
                  f"{r['final']:6.1f}  {r['seconds']:6.1f} s wall, {r['cpu']:6.1f} s CPU, "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    print(f"\nREINFORCE on CartPole-v1: mean of the last {WINDOW} training episodes >= "
          f"{THRESHOLD:g} within {args.budget:,} steps")
    print(f"{'learner':12s} {'successes':>10s} {'median episodes':>16s} {'median steps':>13s}"
          f" {'median CPU s':>13s} {'max CPU s':>10s} {'median wall s':>14s}  steps per seed")
    for name, runs in results.items():
        ok = [r for r in runs if r["steps"] is not None]
        cpu, wall = [r["cpu"] for r in runs], [r["seconds"] for r in runs]
        me = f"{int(np.median([r['episodes'] for r in ok])):,}" if ok else "-"
        ms = f"{int(np.median([r['steps'] for r in ok])):,}" if ok else "-"
        print(f"{name:12s} {len(ok):>5d}/{len(runs):<4d} {me:>16s} {ms:>13s} "
              f"{np.median(cpu):13.1f} {max(cpu):10.1f} {np.median(wall):14.1f}  "
              f"{_fmt(runs, 'steps')}")


if __name__ == "__main__":
    main()
