"""Speed of :class:`rl101.fa.TileCoder` against a plain-Python ``tiles3``-style tile coder, and
Sutton & Barto's Mountain Car numbers with semi-gradient SARSA.

Run ``python -m rl101.bench.tiles`` (``--quick`` for a short look, ``--repeat`` keeps the best
of that many interleaved timings, in CPU time of the process). Two tables:

1. **Features per second.** The same points (uniform over Mountain Car's box, 8 tilings of
   8 x 8) coded by

   * ``rl101``: ``TileCoder.active`` on the whole array at once (vectorised numpy);
   * ``rl101, one point per call``: the same coder called once per point, as a learner that
     steps one environment would;
   * ``tiles3-style Python``: a straightforward transcription of Sutton's ``tiles3`` (float
     quantisation, the ``(q + b) // n`` coordinates with displacement 1, 3, 5, ..., a dict as
     index table), one point at a time;

   a "feature" is one active tile (8 per point); the ratio is measured in the same run.
   Both coders induce the same partition of the box into tiles (the test suite checks it).
2. **Mountain Car, semi-gradient SARSA, alpha = 0.5/8.** Gymnasium's ``MountainCar-v0`` with
   the 200-step limit lifted, 500 episodes, one run per seed: mean steps per episode over
   episodes 91-100 and 491-500 (Sutton & Barto's figure 10.2 shows about 140 and 125), plus
   the mean of the same numbers over 100 vectorised runs (:func:`rl101.fa.mountain_car_sarsa`).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import gymnasium as gym
import numpy as np

from rl101 import fa

__all__ = ["Tiles3", "main", "mountain_car_table", "tile_table"]


class Tiles3:
    """A straightforward Python tile coder in the style of Sutton's ``tiles3.py``.

    ``tiles(point)`` returns ``n_tilings`` indices; tiles are numbered in order of first use
    through a dict (``tiles3``'s ``IHT`` without its overflow handling).
    """

    def __init__(self, low, high, n_tiles: int, n_tilings: int) -> None:
        self.low = [float(v) for v in low]
        self.scale = [n_tiles / (h - lo) for lo, h in zip(low, high, strict=True)]
        self.high = [float(v) for v in high]
        self.n_tilings = n_tilings
        self.table: dict[tuple, int] = {}

    def tiles(self, point) -> list[int]:
        n = self.n_tilings
        qs = [math.floor((min(max(p, lo), hi) - lo) * sc * n)
              for p, lo, hi, sc in zip(point, self.low, self.high, self.scale, strict=True)]
        out = []
        for tiling in range(n):
            b = tiling
            coords = [tiling]
            for q in qs:
                coords.append((q + b) // n)
                b += tiling * 2
            key = tuple(coords)
            index = self.table.get(key)
            if index is None:
                index = self.table[key] = len(self.table)
            out.append(index)
        return out


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def tile_table(n_points: int, repeat: int, rng: np.random.Generator) -> list[str]:
    coder = fa.mountain_car_tiles()
    low, high = coder.low, coder.high
    pts = rng.uniform(low, high, size=(n_points, 2))
    listed = pts.tolist()
    n_slow = max(1, n_points // 10)
    ref = Tiles3(low, high, 8, 8)
    t_vec = t_one = t_py = math.inf
    for _ in range(repeat):  # interleaved
        t_vec = min(t_vec, _best(lambda: coder.active(pts), 1))
        t_one = min(t_one, _best(lambda: [coder.active(p) for p in pts[:n_slow]], 1))
        t_py = min(t_py, _best(lambda: [ref.tiles(p) for p in listed[:n_slow]], 1))
    per = coder.n_tilings
    rows = [("rl101 TileCoder.active, whole array", n_points * per / t_vec),
            ("rl101 TileCoder.active, one point per call", n_slow * per / t_one),
            ("tiles3-style Python, one point per call", n_slow * per / t_py)]
    py = rows[-1][1]
    lines = [f"Tile coding, 8 tilings of 8 x 8 over Mountain Car's box; {n_points:,} points "
             f"(vectorised), {n_slow:,} (per call); best of {repeat}, CPU time",
             "", "| coder | features per second | ratio to tiles3-style Python |",
             "|---|---:|---:|"]
    lines += [f"| {name} | {rate:,.0f} | {rate / py:.1f}x |" for name, rate in rows]
    return lines


def mountain_car_table(n_episodes: int, seeds: list[int], n_vector_runs: int) -> list[str]:
    alpha = 0.5 / 8
    lo, hi = (90, 100), (n_episodes - 10, n_episodes)
    lines = [f"Mountain Car, semi-gradient SARSA, 8 tilings, alpha = 0.5/8, epsilon = 0, "
             f"{n_episodes} episodes", "",
             f"| run | mean steps, episodes 91-100 | mean steps, episodes {hi[0] + 1}-{hi[1]} "
             "| wall s | CPU s |", "|---|---:|---:|---:|---:|"]
    for seed in seeds:
        env = gym.make("MountainCar-v0", max_episode_steps=100_000)  # lift the 200-step cut
        t0, c0 = time.perf_counter(), time.process_time()
        out = fa.semi_gradient_sarsa(env, fa.mountain_car_tiles(), n_episodes=n_episodes,
                                     alpha=alpha, rng=np.random.default_rng(seed))
        L = out.history["length"]
        lines.append(f"| Gymnasium env, seed {seed} | {L[lo[0]:lo[1]].mean():.1f} | "
                     f"{L[hi[0]:hi[1]].mean():.1f} | {time.perf_counter() - t0:.1f} | "
                     f"{time.process_time() - c0:.1f} |")
    if n_vector_runs:
        t0, c0 = time.perf_counter(), time.process_time()
        res = fa.mountain_car_sarsa(n_runs=n_vector_runs, n_episodes=n_episodes, alpha=alpha,
                                    rng=np.random.default_rng(0))
        S = res.steps
        lines.append(f"| mean of {n_vector_runs} vectorised runs | "
                     f"{S[:, lo[0]:lo[1]].mean():.1f} | {S[:, hi[0]:hi[1]].mean():.1f} | "
                     f"{time.perf_counter() - t0:.1f} | {time.process_time() - c0:.1f} |")
    lines.append(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rl101.bench.tiles", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seeds", type=int, nargs="*", default=[0],
                        help="Gymnasium runs of the Mountain Car table (default: one, seed 0)")
    parser.add_argument("--vector-runs", type=int, default=100)
    parser.add_argument("--no-mountain-car", action="store_true")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    print("\n".join(tile_table(2_000 if args.quick else 200_000, max(1, args.repeat), rng)))
    if not args.no_mountain_car:
        print()
        n_ep = 110 if args.quick else 500
        print("\n".join(mountain_car_table(n_ep, args.seeds, 4 if args.quick
                                           else args.vector_runs)))
    print(f"\ntotal wall time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
