"""PPO benchmarks: rl101's :func:`rl101.ac.ppo` on CartPole-v1 beside Stable-Baselines3's PPO,
and the ablation of PPO's implementation details.

Run ``python -m rl101.bench.ppo`` (``--seeds 10``; ``--budget 100000`` environment steps;
``--no-sb3`` to skip the peer; ``--ablation`` for the ablation table instead; ``--variants``
to pick some of its rows). For each seed ``i``:

* ``rl101``: :func:`~rl101.ac.ppo` with its defaults (RL Baselines3 Zoo's tuned CartPole-v1
  settings: 8 environments x 32 steps, minibatches of 256, 20 epochs, gamma 0.98, lambda 0.8,
  learning rate 1e-3 and clip 0.2 annealed linearly to 0), ``rng`` from
  ``np.random.SeedSequence(i)``;
* ``SB3``: ``stable_baselines3.PPO("MlpPolicy", ...)`` with the same zoo settings on
  ``make_vec_env("CartPole-v1", n_envs=8, seed=i)`` and ``seed=i`` (a dev-only peer; never
  imported by rl101 itself);

both evaluated every ``--eval-every`` steps (and at the end) by the mean undiscounted return
of 10 greedy episodes on a separate CartPole-v1 (seeded ``10_000 + i``). A run **succeeds**
when the greedy mean at the end of the budget is >= 475 (the table also gives the first
evaluation at which it reached 475). Times: CPU time of the process (one torch thread) and
wall time (which a shared, loaded machine inflates).

The ablation (``--ablation``) switches off one detail at a time from rl101's defaults:
advantage normalisation, gradient-norm clipping, learning-rate (and clip-range) annealing,
orthogonal initialisation, and bootstrapping at truncations; and switches value clipping
on (0.2). Same seeds, same budget, same success rule.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rl101 import ac
from rl101.bench._runs import greedy_mean, record, run_seed

__all__ = ["VARIANTS", "ZOO", "main", "run_rl101", "run_sb3"]

#: RL Baselines3 Zoo, hyperparams/ppo.yml, CartPole-v1 (learning_rate lin_0.001,
#: clip_range lin_0.2)
ZOO = dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0)
N_ENVS = 8
THRESHOLD = 475.0

#: The ablation: name -> keyword arguments of rl101.ac.ppo that differ from its defaults.
VARIANTS = {
    "defaults": {},
    "no advantage normalisation": {"normalize_advantage": False},
    "no gradient clipping": {"max_grad_norm": None},
    "no annealing (lr, clip)": {"anneal_lr": False, "anneal_clip": False},
    "default (uniform) init": {"orthogonal_init": False},
    "value clipping 0.2": {"clip_value": 0.2},
    "truncation = termination": {"bootstrap_truncation": False},
}


def _greedy_mean(act, seed: int, n: int = 10) -> float:
    return greedy_mean("CartPole-v1", act, seed, n)


def run_rl101(seed: int, budget: int, eval_every: int, **kwargs) -> dict:
    """One seed of rl101's PPO; returns the first step at which the greedy mean was >= 475
    (None if never), the final greedy mean, and the seconds."""
    return run_seed(ac.ppo, "CartPole-v1", seed, budget, eval_every, THRESHOLD, **kwargs)


def run_sb3(seed: int, budget: int, eval_every: int) -> dict:
    """One seed of Stable-Baselines3's PPO with the zoo settings."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    scores = []

    def act_of(model):
        return lambda obs: int(model.predict(obs, deterministic=True)[0])

    class Check(BaseCallback):
        def _on_rollout_end(self) -> None:
            if self.num_timesteps >= (len(scores) + 1) * eval_every:
                scores.append((self.num_timesteps, _greedy_mean(act_of(self.model),
                                                                10_000 + seed)))

        def _on_step(self) -> bool:
            return True

    def linear(start):
        return lambda progress_remaining: progress_remaining * start

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        t, c = time.perf_counter(), time.process_time()
        env = make_vec_env("CartPole-v1", n_envs=N_ENVS, seed=seed)
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                    learning_rate=linear(1e-3), clip_range=linear(0.2), **ZOO)
        model.learn(total_timesteps=budget, callback=Check())
        scores.append((model.num_timesteps, _greedy_mean(act_of(model), 10_000 + seed)))
        seconds, cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        torch.set_num_threads(before)
    return record(scores, seconds, cpu, THRESHOLD)


def _fmt_steps(runs) -> str:
    return " ".join("-" if r["steps"] is None else f"{r['steps'] // 1000}k" for r in runs)


def _table(title, results, n):
    print(title)
    print(f"{'learner':30s} {'successes':>10s} {'median steps':>13s} {'final mean':>11s}"
          f" {'median CPU s':>13s} {'max CPU s':>10s} {'median wall s':>14s}"
          "  first step >= 475 per seed")
    for name, runs in results.items():
        ok = sum(r["final"] >= THRESHOLD for r in runs)
        reached = [r["steps"] for r in runs if r["steps"] is not None]
        cpu, wall = [r["cpu"] for r in runs], [r["seconds"] for r in runs]
        med = f"{int(np.median(reached)):,}" if reached else "-"
        print(f"{name:30s} {ok:>5d}/{len(runs):<4d} {med:>13s} "
              f"{np.mean([r['final'] for r in runs]):11.1f} {np.median(cpu):13.1f} "
              f"{max(cpu):10.1f} {np.median(wall):14.1f}  {_fmt_steps(runs)}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=100_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--no-sb3", action="store_true")
    parser.add_argument("--ablation", action="store_true")
    parser.add_argument("--variants", nargs="*", default=None,
                        help="names of VARIANTS rows (default: all)")
    args = parser.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)

    if args.ablation:
        names = args.variants or list(VARIANTS)
        learners = [(n, (lambda s, b, e, kw=VARIANTS[n]: run_rl101(s, b, e, **kw)))
                    for n in names]
    else:
        learners = [("rl101", run_rl101)] + ([] if args.no_sb3 else [("SB3", run_sb3)])
    results = {name: [] for name, _ in learners}
    for seed in seeds:
        for name, fn in learners:   # interleaved, so that all see the same machine load
            r = fn(seed, args.budget, args.eval_every)
            results[name].append(r)
            print(f"  seed {seed} {name:30s} first >= 475: "
                  f"{r['steps'] if r['steps'] is not None else 'never':>7}  final "
                  f"{r['final']:6.1f}  {r['seconds']:6.1f} s wall, {r['cpu']:6.1f} s CPU",
                  flush=True)
    what = "ablation of rl101's PPO" if args.ablation else "PPO"
    _table(f"\n{what} on CartPole-v1: success = greedy mean return of 10 episodes >= "
           f"{THRESHOLD:g} after {args.budget:,} steps (evaluated every {args.eval_every:,}), "
           f"seeds {seeds.start}..{seeds.stop - 1} ({len(seeds)} seeds)", results, len(seeds))


if __name__ == "__main__":
    main()
