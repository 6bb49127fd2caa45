"""Chapter 11's benchmarks: MCTS speed, AlphaZero on tic-tac-toe and on Connect-4.

``python -m rl101.bench.alphazero [speed] [tictactoe] [connect4] [--seed N] [--cpu-minutes M]``
prints three tables (all three parts by default):

* **speed** -- MCTS simulations per second on tic-tac-toe from the empty board with a uniform
  prior (value 0 at non-terminal leaves; and with random rollouts), for the straightforward
  pure-Python search (:func:`rl101.alphazero.mcts_python`, one object per node) and the
  vectorised :class:`rl101.alphazero.BatchMCTS` on B trees at once, measured in the same run;
  both give the same visit counts (checked);
* **tictactoe** -- AlphaZero trained for a few CPU-minutes, then the network's policy alone
  (no search) and with a 50-simulation search against the perfect player over **all** of the
  perfect player's tie-breaks, moving first and second;
* **connect4** -- AlphaZero trained for at most ``--cpu-minutes`` (default 10) of CPU time,
  then 100 games against depth-2 minimax (the policy alone and with search) and the fraction of
  its moves that the exact solver calls optimal on random late positions.

The machine is shared: each table reports wall and CPU seconds and the load average.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from rl101 import alphazero as az
from rl101.envs import games


def _load() -> str:
    try:
        return "load average %.1f %.1f %.1f" % os.getloadavg()
    except OSError:  # pragma: no cover
        return "load average unknown"


def _rate(fn, seconds: float) -> float:
    """Simulations per second of ``fn() -> n_simulations`` over about ``seconds``."""
    n, t0 = 0, time.process_time()
    while True:
        n += fn()
        dt = time.process_time() - t0
        if dt >= seconds:
            return n / dt


def speed(seconds: float = 2.0, n_simulations: int = 200) -> list[tuple]:
    """Rows (search, evaluator, trees, simulations/s of CPU time, ratio to pure Python)."""
    g = games.TicTacToe()
    root = g.initial()
    rows = []
    for label, rollout in (("uniform prior, v = 0", False), ("random rollouts", True)):
        rng = np.random.default_rng(0)
        base = _rate(lambda: az.mcts_python(g, root, n_simulations=n_simulations, rng=rng,
                                            rollout=rollout).sum(), seconds)
        rows.append(("pure Python (mcts_python)", label, 1, base, 1.0))
        ev = az.rollout_evaluator(g, rng) if rollout else az.uniform_evaluator(g)
        mcts = az.BatchMCTS(g, ev)
        for B in (1, 64, 256):
            roots = np.zeros((B, 2), dtype=np.int64)
            r = _rate(lambda: mcts.search(roots, n_simulations)[0].sum(), seconds)
            rows.append(("vectorised (BatchMCTS)", label, B, r, r / base))
    # the same rules: the same visit counts
    N1 = az.mcts_python(g, root, n_simulations=n_simulations)
    N2, _ = az.mcts_search(g, root, n_simulations=n_simulations,
                           evaluate=az.uniform_evaluator(g))
    assert (N1 == N2).all()
    return rows


def tictactoe(seed: int = 0, n_iterations: int = 40, cpu_minutes: float = 5.0) -> dict:
    g = games.TicTacToe()
    t0, c0 = time.perf_counter(), time.process_time()
    trained = az.train(g, rng=np.random.default_rng(seed), n_iterations=n_iterations,
                       games_per_iteration=64, n_simulations=50,
                       cpu_budget=60 * cpu_minutes)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"trained": trained, "wall": wall, "cpu": cpu,
            "policy": az.versus_perfect(az.policy_player(trained)),
            "search": az.versus_perfect(az.mcts_player(trained, 50)),
            "load": _load()}


def late_positions(n: int, rng: np.random.Generator, stones=(28, 34)) -> list:
    """Non-terminal Connect-4 positions after uniformly random play with ``stones`` stones."""
    return games.random_positions(games.ConnectFour(), n, rng, *stones)


def solver_accuracy(trained: az.Trained, positions, n_simulations: int = 0) -> tuple[float, float]:
    """(fraction of optimal moves, fraction of positions where some move is not optimal)."""
    g = trained.game
    table: dict = {}
    ok = hard = 0
    ev = az.network_evaluator(trained.net, g)
    for s in positions:
        values = games.connect4_move_values(s, table=table)
        best = max(values.values())
        hard += any(v < best for v in values.values())
        if n_simulations:
            N, _ = az.mcts_search(g, s, n_simulations=n_simulations, evaluate=ev)
            a = int(np.argmax(N))
        else:
            a = trained.act(s)
        ok += values[a] == best
    return ok / len(positions), hard / len(positions)


def connect4(seed: int = 0, cpu_minutes: float = 10.0, n_games: int = 100,
             n_simulations: int = 100, wall_minutes: float | None = None,
             n_positions: int = 200) -> dict:
    g = games.ConnectFour()
    rng = np.random.default_rng(seed)
    t0, c0 = time.perf_counter(), time.process_time()
    trained = az.train(g, rng=rng, n_iterations=10_000, games_per_iteration=64,
                       n_simulations=50, hidden=256, buffer_size=60_000,
                       temperature_moves=10, cpu_budget=60 * cpu_minutes,
                       time_budget=None if wall_minutes is None else 60 * wall_minutes)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ev = az.network_evaluator(trained.net, g)
    opp = games.MinimaxPlayer(2)
    out = {"trained": trained, "wall": wall, "cpu": cpu}
    out["policy_vs_minimax2"] = az.arena(g, ev, opp, n_games=n_games, n_simulations=0,
                                         rng=np.random.default_rng(seed + 1))
    out["search_vs_minimax2"] = az.arena(g, ev, opp, n_games=n_games,
                                         n_simulations=n_simulations,
                                         rng=np.random.default_rng(seed + 2))
    pos = late_positions(n_positions, np.random.default_rng(seed + 3))
    out["solver_policy"] = solver_accuracy(trained, pos)
    out["solver_search"] = solver_accuracy(trained, pos, n_simulations)
    out["load"] = _load()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="*", default=["speed", "tictactoe", "connect4"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cpu-minutes", type=float, default=10.0)
    ap.add_argument("--wall-minutes", type=float, default=None,
                    help="also stop Connect-4 training after this wall-clock time")
    ap.add_argument("--positions", type=int, default=200,
                    help="late Connect-4 positions scored by the exact solver")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if "speed" in args.parts:
        print(f"## MCTS speed, tic-tac-toe from the empty board, 200 simulations per search "
              f"({_load()})\n")
        print("| search | leaf evaluation | trees | simulations / CPU-s | ratio |")
        print("|---|---|---:|---:|---:|")
        for name, ev, B, r, ratio in speed():
            print(f"| {name} | {ev} | {B} | {r:,.0f} | {ratio:.2f}x |")
        print(flush=True)
    if "tictactoe" in args.parts:
        r = tictactoe(args.seed)
        h = r["trained"].history
        print(f"## AlphaZero, tic-tac-toe (seed {args.seed}): {len(h)} iterations, "
              f"{h['games'][-1]} games, {r['cpu']:.0f} CPU-s ({r['wall']:.0f} s wall, "
              f"{r['load']})\n")
        print("| player | vs perfect, moving first (W/D/L) | moving second (W/D/L) |")
        print("|---|---|---|")
        for k, label in (("policy", "network policy alone"), ("search", "with 50-simulation MCTS")):
            print(f"| {label} | {r[k]['first']} | {r[k]['second']} |")
        print(flush=True)
    if "connect4" in args.parts:
        r = connect4(args.seed, args.cpu_minutes, wall_minutes=args.wall_minutes,
                     n_positions=args.positions)
        h = r["trained"].history
        print(f"## AlphaZero, Connect-4 (seed {args.seed}): {len(h)} iterations, "
              f"{h['games'][-1]} games, {r['cpu']:.0f} CPU-s ({r['wall']:.0f} s wall, "
              f"{r['load']})\n")
        print(f"| player | vs depth-2 minimax, 100 games (W/D/L) | optimal moves on "
              f"{args.positions} late positions (exact solver) |")
        print("|---|---|---|")
        print(f"| network policy alone | {r['policy_vs_minimax2']} | "
              f"{r['solver_policy'][0]:.1%} |")
        print(f"| with 100-simulation MCTS | {r['search_vs_minimax2']} | "
              f"{r['solver_search'][0]:.1%} |")
        print(f"\n(late positions: 28-34 stones after random play; in "
              f"{r['solver_policy'][1]:.0%} of them some move is not optimal)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
