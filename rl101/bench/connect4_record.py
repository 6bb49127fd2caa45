"""Record chapter 11's Connect-4 benchmark as JSON, for the page to draw its table from.

    python -m rl101.bench.connect4_record --out book/data/connect4.json [--seeds 0] \
        [--cpu-minutes 10] [--positions 200]

For each seed, :func:`rl101.bench.alphazero.connect4` (AlphaZero trained on Connect-4 for at
most ``--cpu-minutes`` of CPU, one torch thread; then 100 games against depth-2 minimax with
the network's policy alone and with a 100-simulation search, and the share of its moves that
the exact solver calls optimal on ``--positions`` random late positions). The file holds the
command, the seeds, the commit, the date, the machine, the load average and, per seed, the
training's iterations, games, CPU and wall seconds, the learning curve (loss per iteration)
and the results: numbers measured by the run, none typed by hand.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys

import torch

from rl101.bench import alphazero as bench
from rl101.bench.dqn_ablation import _git_commit


def record(seed: int, cpu_minutes: float, positions: int) -> dict:
    """One seed's results as plain JSON-able numbers."""
    load0 = os.getloadavg()[0]
    r = bench.connect4(seed, cpu_minutes, n_positions=positions)
    h = r["trained"].history
    wdl = ("wins", "draws", "losses")
    return {
        "seed": seed, "iterations": int(len(h)), "games": int(h["games"][-1]),
        "positions": int(h["positions"][-1]),
        "train_cpu": round(r["cpu"], 1), "train_wall": round(r["wall"], 1),
        "loss": [round(float(v), 4) for v in h["loss"]],
        "value_loss": [round(float(v), 4) for v in h["value_loss"]],
        "games_curve": [int(v) for v in h["games"]],
        "policy_vs_minimax2": dict(zip(wdl, map(int, r["policy_vs_minimax2"]), strict=True)),
        "search_vs_minimax2": dict(zip(wdl, map(int, r["search_vs_minimax2"]), strict=True)),
        "solver_policy": r["solver_policy"][0], "solver_search": r["solver_search"][0],
        "non_trivial_positions": r["solver_policy"][1], "n_positions": positions,
        "load": [round(load0, 1), round(os.getloadavg()[0], 1)],
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, nargs="*", default=[0])
    p.add_argument("--cpu-minutes", type=float, default=10.0)
    p.add_argument("--positions", type=int, default=200)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    runs = []
    for seed in a.seeds:
        runs.append(record(seed, a.cpu_minutes, a.positions))
        print(json.dumps({k: v for k, v in runs[-1].items()
                          if k not in ("loss", "value_loss", "games_curve")}), flush=True)
    doc = {"command": "python -m rl101.bench.connect4_record " + " ".join(
               sys.argv[1:] if argv is None else argv),
           "seeds": a.seeds, "cpu_minutes": a.cpu_minutes, "opponent": "depth-2 minimax",
           "n_games": 100, "n_simulations": 100, "commit": _git_commit(),
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch "
                      f"{torch.__version__}, 1 thread",
           "runs": runs}
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
