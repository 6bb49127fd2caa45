"""DQN benchmarks: rl101's :func:`rl101.dqn.dqn` on CartPole-v1 beside Stable-Baselines3's DQN,
and one-hot DQN on FrozenLake 4x4 against value iteration.

Run ``python -m rl101.bench.dqn`` (``--seeds 10`` by default; ``--budget 50000`` environment
steps; ``--no-sb3`` to skip the peer; ``--frozenlake-only``). For each seed ``i``:

* ``rl101``: :func:`~rl101.dqn.dqn` with its defaults (``--recipe default``) or one of the
  named recipes of :data:`RECIPES` (``--recipe zoo``: RL Baselines3 Zoo's tuned CartPole-v1
  settings, 256 x 256 units, Adam 2.3e-3, 128 gradient steps every 256 steps, target copy
  every 10 steps, epsilon 1 -> 0.04 over 16 % of the budget; the others change one thing),
  ``rng`` from ``np.random.SeedSequence(i)``; ``--ablation`` runs every recipe;
* ``SB3``: ``stable_baselines3.DQN("MlpPolicy", ...)`` with the same zoo settings and
  ``seed=i`` (a dev-only peer; never imported by rl101 itself).

Every run trains for the **whole budget** and is evaluated every ``--eval-every`` steps by the
mean undiscounted return of 10 greedy episodes (the same seeded episodes for both learners and
every evaluation). Two readings per run:

* **first reach**: the first step at which that evaluation reaches 475 (None if never); the
  older benchmark stopped training there;
* **final policy** (the headline): the same evaluation of the network that training ends
  with; a seed succeeds when it is >= 475. The final network can be worse than an earlier one
  (the collapse that chapter 8 teaches), so the two readings differ.

Each record keeps the whole evaluation curve ``[(step, mean return), ...]``, CPU seconds of the
process (one torch thread; in all, and without the evaluations) and CPU seconds per 1,000
training steps; ``--out FILE`` appends one JSON line per run as it ends, ``--json FILE`` writes
every record with the command, commit, date, machine and versions (what
``book/data/dqn-cartpole.json`` holds and the chapter's figure reads), ``--collect`` builds
that document from ``--out`` files, ``--report`` prints the tables of either.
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

__all__ = ["DOUBLE_LR_DECAY", "RECIPES", "RENAMED", "ZOO", "collect", "frozenlake", "main",
           "rename_old", "run_rl101", "run_sb3", "summarise"]

#: RL Baselines3 Zoo, hyperparams/dqn.yml, CartPole-v1
ZOO = dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000,
           gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
           exploration_fraction=0.16, exploration_final_eps=0.04,
           policy_kwargs=dict(net_arch=[256, 256]))

#: The zoo settings as :func:`rl101.dqn.dqn`'s keyword arguments (its defaults before the
#: recipe of issue 18), written out so that ``--recipe zoo`` does not move with the defaults.
ZOO_RL101 = dict(double=False, gamma=0.99, hidden=256, lr=2.3e-3, final_lr=None, batch_size=64,
                 buffer_size=100_000, learning_starts=1000, train_freq=256, gradient_steps=128,
                 target_update=10, tau=1.0, exploration_fraction=0.16, final_epsilon=0.04,
                 loss="huber", max_grad_norm=10.0)

#: The old defaults (Double DQN and the decaying rate on the zoo's recipe; dqn()'s defaults
#: from the first to the third session of 24 December), written out.
DOUBLE_LR_DECAY = dict(ZOO_RL101, double=True, final_lr=0.0)

#: The ablation: the zoo recipe, each change alone, the old defaults with one more change
#: each (the candidates of issue 18 for a final policy that holds), and dqn()'s defaults
#: (``"default"``, no overrides: the old defaults + batch-128). Polyak: tau = 0.02 every 10
#: steps, so that between two training phases (256 steps) the target moves 40 % of the way to
#: the online network instead of all of it. batch-256 / batch-128: 4x / 2x the batch and 1/4 /
#: 1/2 of the gradient steps, the same number of sampled transitions per training phase.
RECIPES = {
    "zoo": ZOO_RL101,
    "double": dict(ZOO_RL101, double=True),
    "polyak": dict(ZOO_RL101, tau=0.02),
    "lr-decay": dict(ZOO_RL101, final_lr=0.0),
    "batch-256": dict(ZOO_RL101, batch_size=256, gradient_steps=32),
    "double+lr-decay": DOUBLE_LR_DECAY,
    # first round of candidates (the third session): gentler updates, slower targets, both
    "double+lr-decay+batch-256": dict(DOUBLE_LR_DECAY, batch_size=256, gradient_steps=32),
    "double+lr-decay+polyak": dict(DOUBLE_LR_DECAY, tau=0.02),
    "double+lr-decay+batch-256+polyak": dict(DOUBLE_LR_DECAY, batch_size=256, gradient_steps=32,
                                             tau=0.02),
    # second round (the fourth session), after batch-256 learned too late on 2 seeds and the
    # Polyak targets slowed learning further: halfway to batch-256, or the same schedule from
    # a smaller starting rate (smaller steps where the runs oscillate)
    "double+lr-decay+batch-128": dict(DOUBLE_LR_DECAY, batch_size=128, gradient_steps=64),
    "double+lr-decay+lr-1e-3": dict(DOUBLE_LR_DECAY, lr=1e-3),
    "default": {},
}

#: Recipe names of records made before dqn()'s defaults became double+lr-decay+batch-128
#: (24 December, fourth session): ``--collect ... --rename-old`` files them under today's
#: names (each renamed record keeps its old name in ``recipe_as_run``; same settings).
RENAMED = {
    "default": "double+lr-decay",
    "default+batch-256": "double+lr-decay+batch-256",
    "default+polyak": "double+lr-decay+polyak",
    "default+batch-256+polyak": "double+lr-decay+batch-256+polyak",
    "default+lr-1e-3": "double+lr-decay+lr-1e-3",
    "default+batch-128": "default",
}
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


def _finish(clock: _Clock, curve: list, final: float, budget: int) -> dict:
    first = next((step for step, score in curve if score >= THRESHOLD), None)
    out = clock.result(first)
    out.update(first_reach=first, final=final, final_ok=bool(final >= THRESHOLD),
               curve=[[int(s), float(v)] for s, v in curve],
               cpu_per_1k=1000.0 * out["train_cpu"] / budget)
    return out


def run_rl101(seed: int, budget: int, eval_every: int, *, stop_at_first: bool = False,
              **overrides) -> dict:
    """One seed of rl101's DQN (its defaults, or ``overrides``), trained for the whole budget
    (or until the first reach with ``stop_at_first``). Returns ``first_reach`` (steps to the
    first evaluation >= 475, None if never), ``final`` (the final network's evaluation),
    ``curve`` (every evaluation), wall and CPU seconds (in all, and without the evaluations),
    ``cpu_per_1k`` (training CPU seconds per 1,000 steps) and the load average."""
    import torch
    _warm_up()
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    curve = []

    def act_batch(net):
        def act(obs):
            with torch.no_grad():
                return net(torch.as_tensor(obs, dtype=torch.float32)).argmax(1).numpy()
        return act

    def check(step, trained):
        score = clock.evaluation(greedy_mean, act_batch(trained.q_net), seed)
        curve.append((step, score))
        return StopIteration if stop_at_first and score >= THRESHOLD else score

    clock = _Clock()
    trained = dqn.dqn(gym.make("CartPole-v1"), n_steps=budget, rng=rng, callback=check,
                      callback_every=eval_every, **overrides)
    # the callback ran after the last step: its evaluation is the returned network's, unless
    # keep_best returned an earlier one (then evaluate that one)
    if trained.info.get("kept") == "best" or not curve or curve[-1][0] != trained.info["steps"]:
        final = clock.evaluation(greedy_mean, act_batch(trained.q_net), seed)
    else:
        final = curve[-1][1]
    return _finish(clock, curve, final, trained.info["steps"])


def run_sb3(seed: int, budget: int, eval_every: int, *, stop_at_first: bool = False) -> dict:
    """One seed of Stable-Baselines3's DQN with the zoo settings (one torch thread), the same
    readings as :func:`run_rl101`."""
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    _warm_up()
    curve = []

    class Check(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every:
                return True

            def act(obs):
                return self.model.predict(obs, deterministic=True)[0]
            score = clock.evaluation(greedy_mean, act, seed)
            curve.append((self.num_timesteps, score))
            return not (stop_at_first and score >= THRESHOLD)

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        clock = _Clock()
        model = DQN("MlpPolicy", gym.make("CartPole-v1"), seed=seed, device="cpu", verbose=0,
                    **ZOO)
        model.learn(total_timesteps=budget, callback=Check())
        # learn() may train once more after the last callback: evaluate what it returns

        def act(obs):
            return model.predict(obs, deterministic=True)[0]
        final = clock.evaluation(greedy_mean, act, seed)
        out = _finish(clock, curve, final, int(model.num_timesteps))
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


def _k(step) -> str:
    return "-" if step is None else f"{step / 1000:g}k"


def rename_old(record: dict) -> dict:
    """A record made before dqn()'s defaults changed, under today's recipe name
    (:data:`RENAMED`; the settings it ran with are the same, its old name is kept in
    ``recipe_as_run``, its command as it was run). Records already renamed, SB3's and those
    of recipes that kept their names are returned unchanged."""
    if record.get("learner") != "rl101" or "recipe_as_run" in record:
        return record
    old = record.get("recipe", "default")
    if old not in RENAMED:
        return record
    return dict(record, recipe=RENAMED[old], recipe_as_run=old)


def summarise(runs: list[dict]) -> dict:
    """The table's numbers for one learner/recipe: ``runs`` are records of one budget."""
    first = [r["first_reach"] for r in runs]
    reached = [f for f in first if f is not None]
    cpu = [r["cpu"] for r in runs]
    per_1k = [r["cpu_per_1k"] for r in runs]
    return {"seeds": [r["seed"] for r in runs], "n": len(runs),
            "final_ok": sum(r["final_ok"] for r in runs),
            "first_ok": len(reached),
            "final": [r["final"] for r in runs], "first_reach": first,
            "median_first": float(np.median(reached)) if reached else None,
            "median_final": float(np.median([r["final"] for r in runs])),
            "median_cpu": float(np.median(cpu)), "max_cpu": float(max(cpu)),
            "median_cpu_per_1k": float(np.median(per_1k)),
            "cpu": cpu}


def _name(r: dict) -> str:
    return r["learner"] if r["learner"] != "rl101" else f"rl101:{r.get('recipe', 'default')}"


def table(records: list[dict]) -> str:
    """The side-by-side table of run records (what :func:`run_rl101` returns, with
    ``learner``, ``recipe``, ``seed``, ``budget``), one row per learner/recipe and budget."""
    groups: dict = {}
    for r in records:
        groups.setdefault((_name(r), r["budget"]), []).append(r)
    lines = []
    for budget in sorted({b for _, b in groups}):
        lines.append(f"DQN on CartPole-v1, {budget:,} steps: final policy = mean return of 10 "
                     f"greedy episodes of the final network >= {THRESHOLD:g}; first reach = "
                     f"steps to the first evaluation >= {THRESHOLD:g}")
        lines.append(f"{'learner':18s} {'final>=475':>10s} {'first reach':>11s} "
                     f"{'med. first':>10s} {'CPU s/seed med/max':>19s} {'CPU s/1k':>8s}  "
                     f"final return per seed | first reach per seed")
        for (name, b), runs in groups.items():
            if b != budget:
                continue
            runs = sorted(runs, key=lambda r: r["seed"])
            m = summarise(runs)
            med = "-" if m["median_first"] is None else f"{m['median_first']:,.0f}"
            lines.append(
                f"{name:18s} {m['final_ok']:>6d}/{m['n']:<3d} {m['first_ok']:>7d}/{m['n']:<3d} "
                f"{med:>10s} {m['median_cpu']:9.1f}/{m['max_cpu']:<9.1f} "
                f"{m['median_cpu_per_1k']:8.2f}  "
                + " ".join(f"{v:.0f}" for v in m["final"]) + " | "
                + " ".join(_k(f) for f in m["first_reach"]))
        lines.append(f"seeds: {sorted({r['seed'] for r in records if r['budget'] == budget})}")
    return "\n".join(lines)


def _records(path) -> list[dict]:
    """Run records from a JSON-lines file (``--out``) or a JSON document (``--json``)."""
    with open(path) as f:
        text = f.read()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        doc = None                       # several lines: one record each
    if isinstance(doc, dict):
        return doc["runs"] if "runs" in doc else [doc]
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def _commit() -> str:
    import subprocess
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)),
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def collect(records: list[dict], command: str) -> dict:
    """The JSON document of a benchmark: its runs, how they were made, and the summaries."""
    import platform

    import torch
    try:
        from importlib.metadata import version
        sb3 = version("stable_baselines3")
    except Exception:  # noqa: BLE001 - the peer is optional
        sb3 = None
    groups: dict = {}
    for r in records:
        groups.setdefault(f"{_name(r)}@{r['budget']}", []).append(r)
    dates = sorted(r["date"] for r in records if "date" in r)
    now = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return {
        "benchmark": "rl101.bench.dqn",
        "command": command,
        "commit": _commit(),
        "date": (dates[0] if dates[0] == dates[-1] else f"{dates[0]} to {dates[-1]}")
        if dates else now,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores "
                   f"({platform.processor() or platform.platform()}), shared; one torch thread",
        "versions": {"torch": torch.__version__, "gymnasium": gym.__version__,
                     "stable_baselines3": sb3, "numpy": np.__version__},
        "threshold": THRESHOLD,
        "recipes": {k: {kk: vv for kk, vv in v.items()} for k, v in RECIPES.items()},
        "zoo": ZOO,
        "summary": {k: summarise(sorted(v, key=lambda r: r["seed"]))
                    for k, v in groups.items()},
        "runs": records,
    }


def main(argv=None) -> None:
    import shlex
    import sys
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=50_000)
    parser.add_argument("--eval-every", type=int, default=1000)
    parser.add_argument("--recipe", choices=list(RECIPES), action="append",
                        help="rl101's recipe (repeatable; default: dqn()'s defaults)")
    parser.add_argument("--ablation", action="store_true", help="every recipe of RECIPES")
    parser.add_argument("--stop-at-first", action="store_true",
                        help="stop each run at its first reach (the older benchmark)")
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--only", choices=["rl101", "SB3"], help="run one learner only")
    parser.add_argument("--frozenlake-only", action="store_true")
    parser.add_argument("--no-frozenlake", action="store_true")
    parser.add_argument("--out", help="append one JSON line per run to this file")
    parser.add_argument("--json", help="write every record of this run (or of --collect) "
                                       "as one JSON document with its metadata")
    parser.add_argument("--collect", nargs="+", metavar="FILE",
                        help="read these --out / --json files instead of running")
    parser.add_argument("--paired", metavar="FILE",
                        help="with --collect --json: runs of SB3 and rl101 made side by side "
                             "(same seed, same time, one process each), kept apart under "
                             "'paired' for the CPU comparison (not in the summaries)")
    parser.add_argument("--rename-old", action="store_true",
                        help="with --collect: the records were made before the defaults "
                             "changed; file them under today's recipe names (RENAMED)")
    parser.add_argument("--report", help="print the tables of a file written by --out or "
                                         "--json, and stop")
    args = parser.parse_args(argv)
    command = "python -m rl101.bench.dqn " + " ".join(shlex.quote(a) for a in
                                                      (sys.argv[1:] if argv is None else argv))

    if args.report:
        print(table(_records(args.report)))
        return
    if args.collect:
        records = [r for path in args.collect for r in _records(path)]
        if args.rename_old:
            records = [rename_old(r) for r in records]
        if args.json:
            doc = collect(records, command)
            doc["commands"] = sorted({r["command"] for r in records if "command" in r})
            if args.paired:
                doc["paired"] = [{k: v for k, v in r.items() if k != "curve"}
                                 for r in _records(args.paired)]
            with open(args.json, "w") as f:
                json.dump(doc, f, indent=1)
        print(table(records))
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
    recipes = list(RECIPES) if args.ablation else (args.recipe or ["default"])
    learners = [(f"rl101:{k}", "rl101", k) for k in recipes]
    if not args.no_sb3:
        learners.append(("SB3", "SB3", None))
    if args.only:
        learners = [x for x in learners if x[1] == args.only]
    records = []
    for seed in seeds:
        for name, learner, recipe in learners:  # interleaved: all see the same machine load
            if learner == "rl101":
                r = run_rl101(seed, args.budget, args.eval_every,
                              stop_at_first=args.stop_at_first, **RECIPES[recipe])
            else:
                r = run_sb3(seed, args.budget, args.eval_every,
                            stop_at_first=args.stop_at_first)
            r = {"learner": learner, "recipe": recipe, "seed": seed, "budget": args.budget,
                 "eval_every": args.eval_every, "command": command,
                 "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), **r}
            records.append(r)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(r) + "\n")
            print(f"  seed {seed} {name:16s} final {r['final']:5.1f} first reach "
                  f"{_k(r['first_reach']):>5s}  {r['cpu']:6.1f} s CPU ({r['train_cpu']:5.1f} s "
                  f"training, {r['cpu_per_1k']:.2f} s / 1k steps), {r['seconds']:6.1f} s wall, "
                  f"load {r['load_start']:.1f}-{r['load_end']:.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(collect(records, command), f, indent=1)
    print()
    print(table(records))


if __name__ == "__main__":
    main()
