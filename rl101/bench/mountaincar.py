"""The SCOOL deck's MountainCar experiment: DQN with 32, 64 and 128 hidden units against
tabular Q-learning on a discretised state space.

Run ``python -m rl101.bench.mountaincar`` (``--seeds 3``, ``--budget 120000`` environment
steps per run, ``--widths 32 64 128``; ``--out FILE`` appends one JSON line per run and
``--report FILE`` prints the table of such a file). The environment is Gymnasium's
``MountainCar-v0`` as it comes: reward -1 per step, an episode ends at the flag
(``terminated``, a **success**) or after 200 steps (``truncated``). For each seed ``i``
(``rng`` from ``np.random.SeedSequence(i)``):

* ``DQN-h``: :func:`rl101.dqn.dqn` with two hidden layers of ``h`` units and RL Baselines3
  Zoo's MountainCar-v0 settings otherwise (:data:`ZOO_MOUNTAINCAR`: Adam 4e-3, batches of
  128, a memory of 10,000, 8 gradient steps every 16 steps, target copy every 600 steps,
  gamma 0.98, epsilon 1 -> 0.07 over the first 20 % of the budget);
* ``tabular Q``: :func:`rl101.control.q_learning` on a 10 x 10 grid over (position,
  velocity) (:class:`Discretise`), alpha 0.2, gamma 1, epsilon 0, Q = 0 at the start
  (optimistic: every return is negative, so unvisited actions look best and get tried, as
  in Sutton & Barto's Mountain Car). These were chosen among four settings tried on seed 0
  with 60,000 steps (20 x 20 with alpha 0.1, gamma 0.99, epsilon 0.01: no success; 10 x 10
  with the same: 17 successful episodes; 10 x 10, alpha 0.2, gamma 1, epsilon 0: 33;
  15 x 15 and 20 x 20 with that: 9 and 0).

``--sb3 256`` adds Stable-Baselines3's DQN (a dev-only peer) with the same settings and
the given widths (the zoo's own network is 256 x 256): whether a result is the setting's or
rl101's.

All see the same number of environment steps. The table gives, per learner and over the
seeds: the training episodes that reached the flag (in all, and in the last quarter of the
budget), the mean steps per episode over that last quarter, the first step of a successful
episode, the greedy policy's successes and mean steps over 10 evaluation episodes at the end,
and the CPU seconds per run (one torch thread; wall seconds beside them, with the load).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np

from rl101 import control, dqn

__all__ = ["ZOO_MOUNTAINCAR", "Discretise", "main", "run_dqn", "run_sb3", "run_tabular",
           "summary", "table"]

#: RL Baselines3 Zoo, hyperparams/dqn.yml, MountainCar-v0 (its net_arch [256, 256] replaced
#: by the widths of the experiment)
ZOO_MOUNTAINCAR = dict(lr=4e-3, batch_size=128, buffer_size=10_000, learning_starts=1000,
                       gamma=0.98, target_update=600, train_freq=16, gradient_steps=8,
                       exploration_fraction=0.2, final_epsilon=0.07,
                       # the zoo's recipe as it is (dqn()'s defaults add Double DQN and a
                       # decaying learning rate since issue 18; the page's table used neither)
                       double=False, final_lr=None)


class Discretise(gym.ObservationWrapper):
    """A ``Box`` observation cut into a grid of ``bins`` equal cells per dimension:
    ``Discrete(prod(bins))``, cell index in C order (the first dimension varies slowest)."""

    def __init__(self, env: gym.Env, bins=(20, 20)) -> None:
        super().__init__(env)
        self.bins = np.asarray(bins, dtype=np.int64)
        self.low = np.asarray(env.observation_space.low, dtype=float)
        self.high = np.asarray(env.observation_space.high, dtype=float)
        self.observation_space = gym.spaces.Discrete(int(np.prod(self.bins)))

    def observation(self, observation) -> int:
        u = (np.asarray(observation, dtype=float) - self.low) / (self.high - self.low)
        cell = np.clip((u * self.bins).astype(np.int64), 0, self.bins - 1)
        return int(np.ravel_multi_index(tuple(cell), tuple(self.bins)))


def _greedy(env, act, seed: int) -> np.ndarray:
    """Lengths of 10 greedy episodes (200 = never reached the flag)."""
    return -dqn.evaluate(env, act, n_episodes=10, seed=seed)


def summary(lengths, terminated, steps, budget: int) -> dict:
    """Per-run numbers from the training episodes (length, terminated, step at the end)."""
    lengths, terminated, steps = (np.asarray(v) for v in (lengths, terminated, steps))
    last = steps > 0.75 * budget
    hit = np.flatnonzero(terminated)
    return {"episodes": int(lengths.size), "successes": int(terminated.sum()),
            "last_episodes": int(last.sum()), "last_successes": int(terminated[last].sum()),
            "last_mean_steps": float(lengths[last].mean()) if last.any() else None,
            "first_success_step": int(steps[hit[0]]) if hit.size else None}


def run_dqn(width: int, seed: int, budget: int, **overrides) -> dict:
    """One run of DQN with two hidden layers of ``width`` units (``overrides`` replace the
    zoo's settings)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    t, c = time.perf_counter(), time.process_time()
    load = os.getloadavg()[0]
    trained = dqn.dqn(gym.make("MountainCar-v0"), n_steps=budget, rng=rng,
                      hidden=(width, width), **{**ZOO_MOUNTAINCAR, **overrides})
    cpu, wall = time.process_time() - c, time.perf_counter() - t
    h = trained.history
    greedy = _greedy(gym.make("MountainCar-v0"), trained.act, 10_000 + seed)
    return {**summary(h["length"], h["terminated"], h["step"], budget),
            "greedy_successes": int(np.sum(greedy < 200)),
            "greedy_mean_steps": float(greedy.mean()),
            "cpu": cpu, "seconds": wall, "load_start": load, "load_end": os.getloadavg()[0]}


def run_sb3(width: int, seed: int, budget: int, gradient_steps: int = 8) -> dict:
    """One run of Stable-Baselines3's DQN (a dev-only peer) with the same zoo settings and two
    hidden layers of ``width`` units (the zoo's own: 256), on the same seed and budget: it tells
    whether what rl101's DQN does here is the setting's doing or rl101's."""
    import torch
    from stable_baselines3 import DQN

    z = ZOO_MOUNTAINCAR
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        t, c = time.perf_counter(), time.process_time()
        load = os.getloadavg()[0]
        env = gym.wrappers.RecordEpisodeStatistics(gym.make("MountainCar-v0"),
                                                    buffer_length=10**6)
        model = DQN("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                    learning_rate=z["lr"], batch_size=z["batch_size"],
                    buffer_size=z["buffer_size"], learning_starts=z["learning_starts"],
                    gamma=z["gamma"], target_update_interval=z["target_update"],
                    train_freq=z["train_freq"], gradient_steps=gradient_steps,
                    exploration_fraction=z["exploration_fraction"],
                    exploration_final_eps=z["final_epsilon"],
                    policy_kwargs=dict(net_arch=[width, width]))
        model.learn(total_timesteps=budget)
        cpu, wall = time.process_time() - c, time.perf_counter() - t
    finally:
        torch.set_num_threads(before)
    lengths = np.asarray(env.length_queue, dtype=np.int64)   # every finished training episode
    ends = np.cumsum(lengths)
    greedy = _greedy(gym.make("MountainCar-v0"),
                     lambda obs: int(model.predict(obs, deterministic=True)[0]), 10_000 + seed)
    return {**summary(lengths, lengths < 200, ends, budget),
            "greedy_successes": int(np.sum(greedy < 200)),
            "greedy_mean_steps": float(greedy.mean()),
            "cpu": cpu, "seconds": wall, "load_start": load, "load_end": os.getloadavg()[0]}


def run_tabular(seed: int, budget: int, bins=(10, 10), *, alpha: float = 0.2,
                gamma: float = 1.0, epsilon: float = 0.0) -> dict:
    """One run of tabular Q-learning on the discretised car, ``budget`` environment steps
    (episodes run in chunks of 10, the table carried over, until the budget is spent; the
    episode that crosses it is counted, as DQN's last episode is not)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    env = Discretise(gym.make("MountainCar-v0"), bins)
    t, c = time.perf_counter(), time.process_time()
    load = os.getloadavg()[0]
    Q = np.zeros((env.observation_space.n, 3))
    lengths, terminated, steps, total = [], [], [], 0
    while total < budget:
        out = control.q_learning(env, n_episodes=10, gamma=gamma, alpha=alpha,
                                 epsilon=epsilon, rng=rng, Q0=Q)
        Q = out.Q
        for length in out.history["length"].tolist():
            if total >= budget:
                break
            total += int(length)
            lengths.append(int(length))
            terminated.append(int(length) < 200)
            steps.append(min(total, budget))
    cpu, wall = time.process_time() - c, time.perf_counter() - t
    greedy = _greedy(env, lambda s: int(np.argmax(Q[s])), 10_000 + seed)
    return {**summary(lengths, terminated, steps, budget),
            "greedy_successes": int(np.sum(greedy < 200)),
            "greedy_mean_steps": float(greedy.mean()),
            "cpu": cpu, "seconds": wall, "load_start": load, "load_end": os.getloadavg()[0]}


def table(runs: list[dict]) -> str:
    """The experiment's table, one row per learner, from the runs' dicts."""
    learners = list(dict.fromkeys(r["learner"] for r in runs))
    budget = runs[0]["budget"]
    lines = [f"MountainCar-v0 (200-step episodes), {budget:,} environment steps per run; DQN: "
             f"{runs[0].get('gradient_steps', 8)} gradient steps every 16 environment steps",
             "", "| learner | seeds | successful training episodes | in the last quarter "
             "| mean steps, last quarter | first success at step | greedy: successes / 10, "
             "mean steps | CPU s per run | wall s per run | load |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name in learners:
        rs = sorted((r for r in runs if r["learner"] == name), key=lambda r: r["seed"])
        firsts = ["-" if r["first_success_step"] is None else f"{r['first_success_step'] // 1000}k"
                  for r in rs]
        last = [r["last_mean_steps"] for r in rs if r["last_mean_steps"] is not None]
        load = [r["load_start"] for r in rs] + [r["load_end"] for r in rs]
        lines.append(
            f"| {name} | {len(rs)} | "
            f"{sum(r['successes'] for r in rs)}/{sum(r['episodes'] for r in rs)} | "
            f"{sum(r['last_successes'] for r in rs)}/{sum(r['last_episodes'] for r in rs)} | "
            f"{np.mean(last):.0f} | {' '.join(firsts)} | "
            f"{' '.join(str(r['greedy_successes']) for r in rs)}; "
            f"{np.mean([r['greedy_mean_steps'] for r in rs]):.0f} | "
            f"{np.mean([r['cpu'] for r in rs]):.0f} | {np.mean([r['seconds'] for r in rs]):.0f} | "
            f"{min(load):.1f}-{max(load):.1f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m rl101.bench.mountaincar",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=120_000)
    parser.add_argument("--widths", type=int, nargs="*", default=[32, 64, 128])
    parser.add_argument("--gradient-steps", type=int, default=ZOO_MOUNTAINCAR["gradient_steps"],
                        help="DQN's gradient steps every 16 environment steps (the zoo: 8)")
    parser.add_argument("--no-tabular", action="store_true")
    parser.add_argument("--sb3", type=int, nargs="*", default=[], metavar="WIDTH",
                        help="also Stable-Baselines3's DQN with these widths (the zoo's: 256)")
    parser.add_argument("--out", help="append one JSON line per run to this file")
    parser.add_argument("--report", help="print the table of a file written by --out, and stop")
    args = parser.parse_args(argv)
    if args.report:
        with open(args.report) as f:
            print(table([json.loads(line) for line in f if line.strip()]))
        return
    import torch
    torch.set_num_threads(1)
    runs = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        jobs = [] if args.no_tabular else [("tabular Q", lambda s: run_tabular(s, args.budget))]
        jobs += [(f"DQN-{w}", lambda s, w=w: run_dqn(w, s, args.budget,
                                                       gradient_steps=args.gradient_steps))
                 for w in args.widths]
        jobs += [(f"SB3 DQN-{w}", lambda s, w=w: run_sb3(w, s, args.budget,
                                                           gradient_steps=args.gradient_steps))
                 for w in args.sb3]
        for name, fn in jobs:
            r = {"learner": name, "seed": seed, "budget": args.budget,
                 "gradient_steps": args.gradient_steps, **fn(seed)}
            runs.append(r)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(r) + "\n")
            print(f"  seed {seed} {name:10s} successes {r['successes']}/{r['episodes']}, last "
                  f"quarter {r['last_successes']}/{r['last_episodes']}, greedy "
                  f"{r['greedy_successes']}/10, {r['cpu']:.0f} s CPU, {r['seconds']:.0f} s wall",
                  flush=True)
    print()
    print(table(runs))


if __name__ == "__main__":
    main()
