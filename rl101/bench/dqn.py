"""DQN benchmarks: rl101's :func:`rl101.dqn.dqn` on CartPole-v1 beside Stable-Baselines3's DQN,
and one-hot DQN on FrozenLake 4x4 against value iteration.

Run ``python -m rl101.bench.dqn`` (``--seeds 10`` by default; ``--budget 50000`` environment
steps; ``--no-sb3`` to skip the peer; ``--frozenlake-only``). For each seed ``i``:

* ``rl101``: :func:`~rl101.dqn.dqn` with its defaults (RL Baselines3 Zoo's tuned CartPole-v1
  settings: 256 x 256 units, Adam 2.3e-3, 128 gradient steps every 256 steps, target copy
  every 10 steps, epsilon 1 -> 0.04 over 16 % of the budget), ``rng`` from
  ``np.random.SeedSequence(i)``;
* ``SB3``: ``stable_baselines3.DQN("MlpPolicy", ...)`` with the same zoo settings and
  ``seed=i`` (a dev-only peer; never imported by rl101 itself);

both evaluated every ``--eval-every`` steps by the mean undiscounted return of 10 greedy
episodes on a separate CartPole-v1 (seeded ``10_000 + i``); a run **succeeds** when that mean
reaches 475 within the budget (training stops there). The table gives, per learner, the
successes, the steps to 475 of each seed and the time per seed, CPU time of the process (one
torch thread each; the time to reach 475, or the whole budget) and wall time (which a shared,
loaded machine inflates).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np

from rl101 import dp, dqn
from rl101.mdp import from_gymnasium

__all__ = ["ZOO", "frozenlake", "main", "run_rl101", "run_sb3"]

#: RL Baselines3 Zoo, hyperparams/dqn.yml, CartPole-v1
ZOO = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000,
           gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
           exploration_fraction=0.16, exploration_final_eps=0.04,
           policy_kwargs=dict(net_arch=[256, 256]))
THRESHOLD = 475.0


def _warm_up() -> None:
    """Import torch's optimizer machinery once before any clock starts (the first
    ``optimizer.step`` of a process imports torch._dynamo: seconds on a loaded machine)."""
    import torch
    p = torch.nn.Parameter(torch.zeros(3))
    opt = torch.optim.Adam([p], lr=1e-3)
    p.sum().backward()
    opt.step()


def greedy_mean(act_batch, seed: int, n: int = 10) -> float:
    """Mean undiscounted return of ``n`` greedy episodes on CartPole-v1, episode ``k`` reset
    with seed ``10_000 * (k + 1) + seed``, all ``n`` run side by side so that the policy sees
    one batch (n, 4) -> (n,) of observations per step."""
    envs = [gym.make("CartPole-v1") for _ in range(n)]
    obs = np.stack([e.reset(seed=10_000 * (k + 1) + seed)[0] for k, e in enumerate(envs)])
    total = np.zeros(n)
    live = np.ones(n, dtype=bool)
    while live.any():
        idx = np.flatnonzero(live)
        actions = np.asarray(act_batch(obs[idx])).reshape(-1)
        for k, a in zip(idx, actions, strict=True):
            o, r, term, trunc, _ = envs[k].step(int(a))
            total[k] += float(r)
            obs[k] = o
            if term or trunc:
                live[k] = False
    return float(total.mean())


class _Clock:
    """Wall and CPU seconds of a run, less the time spent in its evaluations."""

    def __init__(self) -> None:
        self.eval_wall = self.eval_cpu = 0.0
        self.load = os.getloadavg()[0]
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def evaluation(self, fn, *args):
        w, c = time.perf_counter(), time.process_time()
        out = fn(*args)
        self.eval_wall += time.perf_counter() - w
        self.eval_cpu += time.process_time() - c
        return out

    def result(self, steps) -> dict:
        wall, cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu
        return {"steps": steps, "seconds": wall, "cpu": cpu,
                "train_seconds": wall - self.eval_wall, "train_cpu": cpu - self.eval_cpu,
                "load_start": self.load, "load_end": os.getloadavg()[0]}


def run_rl101(seed: int, budget: int, eval_every: int, **overrides) -> dict:
    """One seed of rl101's DQN (its defaults, or ``overrides``); returns steps to 475 (None if
    never), wall and CPU seconds (in all, and without the evaluations) and the load average."""
    import torch
    _warm_up()
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    first = []

    def act_batch(trained):
        def act(obs):
            with torch.no_grad():
                return trained.q_net(torch.as_tensor(obs, dtype=torch.float32)).argmax(1).numpy()
        return act

    def check(step, trained):
        score = clock.evaluation(greedy_mean, act_batch(trained), seed)
        if score >= THRESHOLD:
            first.append(step)
            return StopIteration
        return score

    clock = _Clock()
    dqn.dqn(gym.make("CartPole-v1"), n_steps=budget, rng=rng, callback=check,
            callback_every=eval_every, **overrides)
    return clock.result(first[0] if first else None)


def run_sb3(seed: int, budget: int, eval_every: int) -> dict:
    """One seed of Stable-Baselines3's DQN with the zoo settings (one torch thread)."""
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    _warm_up()
    first = []

    class Check(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every:
                return True
            def act(obs):
                return self.model.predict(obs, deterministic=True)[0]
            if clock.evaluation(greedy_mean, act, seed) >= THRESHOLD:
                first.append(self.num_timesteps)
                return False
            return True

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        clock = _Clock()
        model = DQN("MlpPolicy", gym.make("CartPole-v1"), seed=seed, device="cpu", verbose=0,
                    **ZOO)
        model.learn(total_timesteps=budget, callback=Check())
        out = clock.result(first[0] if first else None)
    finally:
        torch.set_num_threads(before)
    return out


def frozenlake(seed: int = 0) -> dict:
    """One-hot DQN on FrozenLake 4x4 (not slippery, gamma 0.9): is its greedy policy optimal
    in every non-terminal state (value iteration's Q*), and how long did it take?"""
    env = gym.make("FrozenLake-v1", is_slippery=False)
    _warm_up()
    t, c = time.perf_counter(), time.process_time()
    trained = dqn.dqn(env, n_steps=1500, rng=np.random.default_rng(seed), gamma=0.9, hidden=64,
                      lr=3e-3, batch_size=64, learning_starts=200, train_freq=1,
                      gradient_steps=1, target_update=50, exploration_fraction=0.6,
                      final_epsilon=0.1, buffer_size=5000)
    seconds, cpu = time.perf_counter() - t, time.process_time() - c
    mdp = from_gymnasium(env, gamma=0.9)
    Q_star = dp.q_from_v(mdp, dp.value_iteration(mdp, tol=1e-10).V)
    _, pi = trained.greedy_table(mdp.n_states)
    live = np.flatnonzero(~mdp.terminal)
    optimal = bool(np.all(Q_star[live, pi[live]] >= Q_star[live].max(axis=1) - 1e-9))
    return {"optimal": optimal, "seconds": seconds, "cpu": cpu}


def _fmt_steps(runs) -> str:
    return " ".join("-" if r["steps"] is None else f"{r['steps'] // 1000}k" for r in runs)


def table(results: dict, eval_every: int) -> str:
    """The side-by-side table: ``results`` maps a learner's name to its runs (dicts with
    ``seed`` and what :func:`run_rl101` returns), in seed order."""
    lines = []
    budget = next(iter(results.values()))[0]["budget"]
    for name, runs in results.items():
        seeds = [r["seed"] for r in runs]
        lines.append(f"{name}: seeds {seeds}")
    lines.append(f"DQN on CartPole-v1: greedy mean return of 10 episodes >= {THRESHOLD:g} within "
                 f"{budget:,} steps (evaluated every {eval_every:,})")
    lines.append(f"{'learner':8s} {'successes':>10s} {'median steps':>13s} {'median CPU s':>13s}"
                 f" {'max CPU s':>10s} {'max train CPU s':>16s} {'median wall s':>14s}"
                 f" {'load':>10s}  steps to 475 per seed")
    for name, runs in results.items():
        ok = [r["steps"] for r in runs if r["steps"] is not None]
        cpu, wall = [r["cpu"] for r in runs], [r["seconds"] for r in runs]
        train = [r.get("train_cpu", r["cpu"]) for r in runs]
        load = [r.get("load_start", np.nan) for r in runs] + [r.get("load_end", np.nan)
                                                             for r in runs]
        med = f"{int(np.median(ok)):,}" if ok else "-"
        lines.append(f"{name:8s} {len(ok):>5d}/{len(runs):<4d} {med:>13s} {np.median(cpu):13.1f} "
                     f"{max(cpu):10.1f} {max(train):16.1f} {np.median(wall):14.1f} "
                     f"{np.nanmin(load):4.1f}-{np.nanmax(load):<4.1f}  {_fmt_steps(runs)}")
    return "\n".join(lines)


def _read(path) -> dict:
    results: dict = {}
    with open(path) as f:
        for line in f:
            if line.strip():
                r = json.loads(line)
                results.setdefault(r["learner"], []).append(r)
    return {k: sorted(v, key=lambda r: r["seed"]) for k, v in results.items()}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=50_000)
    parser.add_argument("--eval-every", type=int, default=1000)
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--only", choices=["rl101", "SB3"], help="run one learner only")
    parser.add_argument("--frozenlake-only", action="store_true")
    parser.add_argument("--no-frozenlake", action="store_true")
    parser.add_argument("--out", help="append one JSON line per run to this file")
    parser.add_argument("--report", help="print the table of a file written by --out, and stop")
    args = parser.parse_args(argv)

    if args.report:
        print(table(_read(args.report), args.eval_every))
        return
    if not args.no_frozenlake:
        fl = [frozenlake(s) for s in range(3)]
        print("One-hot DQN on FrozenLake 4x4 (is_slippery=False, gamma 0.9, 1,500 steps), "
              "3 seeds")
        print(f"  greedy policy optimal (= value iteration's, up to ties): "
              f"{sum(r['optimal'] for r in fl)}/3; wall seconds: "
              + " ".join(f"{r['seconds']:.1f}" for r in fl) + "; CPU seconds: "
              + " ".join(f"{r['cpu']:.1f}" for r in fl)
              + f"; load {os.getloadavg()[0]:.1f}", flush=True)
    if args.frozenlake_only:
        return

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    learners = [("rl101", run_rl101)] + ([] if args.no_sb3 else [("SB3", run_sb3)])
    if args.only:
        learners = [(n, f) for n, f in learners if n == args.only]
    results = {name: [] for name, _ in learners}
    for seed in seeds:
        for name, fn in learners:   # interleaved, so that both see the same machine load
            r = {"learner": name, "seed": seed, "budget": args.budget,
                 **fn(seed, args.budget, args.eval_every)}
            results[name].append(r)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(r) + "\n")
            print(f"  seed {seed} {name:6s} steps to 475: "
                  f"{r['steps'] if r['steps'] is not None else 'never':>6}  "
                  f"{r['seconds']:6.1f} s wall, {r['cpu']:6.1f} s CPU "
                  f"({r['train_cpu']:5.1f} s training), load {r['load_start']:.1f}"
                  f"-{r['load_end']:.1f}", flush=True)
    print()
    print(table(results, args.eval_every))


if __name__ == "__main__":
    main()
