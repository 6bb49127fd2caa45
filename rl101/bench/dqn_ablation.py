r"""DQN's parts, switched off and on one at a time, on one small network task.

    python -m rl101.bench.dqn_ablation [--seeds 5] [--steps 15000] [--out FILE.json]

Chapter 7 says the *deadly triad* (function approximation, bootstrapping, off-policy data)
can make the values diverge, and chapter 8 that DQN's replay buffer and target network are
what tame it. This script measures that claim, and the three extensions chapter 8 describes,
with one network task and one training loop in which each variant differs by one switch:

=====================  ==========================================================================
variant                what changes
=====================  ==========================================================================
DQN                    uniform replay from a memory of ``buffer_size``, target network copied
                       every ``target_update`` steps (Mnih et al., 2015)
no replay              the minibatch is drawn from the last ``batch_size`` transitions only
                       (consecutive, correlated: the memory *is* the minibatch), same number
                       and size of gradient steps
no target network      the target is computed by the online network itself (under no_grad)
neither                both of the above (Mnih et al.'s Extended Data Table 3 ablates the same
                       two switches on five Atari games)
Double DQN             the online network selects the next action, the target network
                       evaluates it (van Hasselt, Guez & Silver, 2016)
prioritized replay     proportional prioritized replay, priority exponent 0.6, importance
                       exponent 0.4 -> 1 (Schaul et al., 2016)
dueling                :class:`DuelingQNetwork`, :math:`Q = V + A - \mathrm{mean}_b A`
                       (Wang et al., 2016)
=====================  ==========================================================================

Every variant is one call of :func:`rl101.dqn.dqn`, the course's learner, with one of its
switches changed (``replay``, ``target_network``, ``double``, ``prioritized``, ``q_network``),
so what differs between rows is the switch alone.

Measured per run: the greedy policy's mean return on 5 evaluation episodes every
``eval_every`` steps, and the network's mean :math:`\max_a Q(x, a)` on a fixed set of 64
start states. On CartPole-v1 (reward +1 per step, :math:`\gamma = 0.99`) no true value
exceeds :math:`1/(1 - \gamma) = 100`: a larger estimate is an overestimate, and a runaway
one is the divergence the triad warns about.

Seeds: run ``k`` draws everything from ``np.random.SeedSequence(k)`` (the same seed gives
every variant the same initial network and the same first episode); the evaluation episodes
are seeded ``10_000 + k``. ``--out`` writes the results with the command, the seeds, the
commit, the date, the machine's load and the CPU seconds of each run (chapter 8 draws its
table and figure from that file). One torch thread.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import dqn as _dqn

VARIANTS: dict[str, dict] = {
    "DQN": {},
    "no replay": {"replay": False},
    "no target network": {"target": False},
    "neither": {"replay": False, "target": False},
    "Double DQN": {"double": True},
    "prioritized replay": {"prioritized": True},
    "dueling": {"dueling": True},
}

# the settings of every variant (CartPole-v1, small enough for a few CPU seconds per run)
SETTINGS = {"gamma": 0.99, "hidden": 64, "lr": 1e-3, "batch_size": 32, "buffer_size": 10_000,
            "learning_starts": 500, "target_update": 200, "exploration_fraction": 0.25,
            "final_epsilon": 0.05}


class DuelingQNetwork(nn.Module):
    r"""A dueling MLP (Wang et al., 2016): observation (..., obs_dim) -> (..., A).

    .. math:: Q(x, a; \theta) = V(x; \theta) + A(x, a; \theta)
              - \frac{1}{|\mathcal{A}|} \sum_b A(x, b; \theta)

    Two shared hidden layers of ``hidden`` units (as :class:`rl101.dqn.QNetwork`), then a
    value head (1 output) and an advantage head (A outputs); subtracting the mean advantage
    makes :math:`V` and :math:`A` identifiable. Weights uniform in
    :math:`\pm 1/\sqrt{\text{fan-in}}`, drawn from ``generator``.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int = 64, *,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        with torch.random.fork_rng(devices=[]):
            self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(),
                                       nn.Linear(hidden, hidden), nn.ReLU())
            self.value = nn.Linear(hidden, 1)
            self.advantage = nn.Linear(hidden, n_actions)
        with torch.no_grad():
            for layer in (*self.trunk, self.value, self.advantage):
                if isinstance(layer, nn.Linear):
                    bound = 1.0 / float(np.sqrt(layer.in_features))
                    for p in (layer.weight, layer.bias):
                        p.copy_(torch.rand(p.shape, generator=generator) * (2 * bound) - bound)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., obs_dim) -> (..., n_actions)."""
        h = self.trunk(obs)
        a = self.advantage(h)
        return self.value(h) + a - a.mean(dim=-1, keepdim=True)


def train(env: gym.Env, *, n_steps: int, rng: np.random.Generator, replay: bool = True,
          target: bool = True, double: bool = False, prioritized: bool = False,
          dueling: bool = False, gamma: float = 0.99, hidden: int = 64, lr: float = 1e-3,
          batch_size: int = 32, buffer_size: int = 10_000, learning_starts: int = 500,
          target_update: int = 200, exploration_fraction: float = 0.25,
          final_epsilon: float = 0.05, max_grad_norm: float | None = 10.0,
          eval_every: int = 1000, eval_seed: int = 10_000, probe=None) -> dict:
    r"""One run of :func:`rl101.dqn.dqn` with its parts switched on or off; one gradient step
    per environment step (``train_freq = gradient_steps = 1``), Huber loss, Adam at a constant
    ``lr``.

    The switches are :func:`~rl101.dqn.dqn`'s own: ``replay=False`` is ``dqn(replay=False)``
    (learning starts once the memory holds ``batch_size`` transitions), ``target=False`` is
    ``dqn(target_network=False)``, ``dueling`` passes :class:`DuelingQNetwork` as
    ``q_network``; ``prioritized`` anneals the importance exponent from 0.4 to 1 linearly
    over the run. ``probe`` (n, obs_dim) are observations whose mean :math:`\max_a Q` is
    recorded at each evaluation. Returns a dict: ``evals`` [(step, greedy mean return of 5
    episodes seeded ``eval_seed``)], ``q_probe`` [(step, mean max_a Q over probe)],
    ``returns`` (the training episodes' returns), ``cpu`` (CPU seconds of the run).
    """
    cpu0 = time.process_time()
    probe_t = None if probe is None else torch.as_tensor(np.asarray(probe), dtype=torch.float32)
    evals, q_probe = [], []

    def beta(step: int) -> float:  # importance exponent, 0.4 -> 1 linearly over the run
        return min(1.0, 0.4 + 0.6 * step / max(1, n_steps - 1))

    def evaluation(step: int, trained) -> None:
        q_net = trained.q_net

        def act(o):
            with torch.no_grad():
                return int(q_net(torch.from_numpy(trained.encode(o))).argmax())

        eval_env = env.spec.make() if env.spec else env   # a fresh copy, seeded episodes
        evals.append((step, float(_dqn.evaluate(eval_env, act, n_episodes=5,
                                                seed=eval_seed).mean())))
        if probe_t is not None:
            with torch.no_grad():
                q_probe.append((step, float(q_net(probe_t).max(-1).values.mean())))

    trained = _dqn.dqn(
        env, n_steps=n_steps, rng=rng, replay=replay, target_network=target, double=double,
        prioritized=prioritized, priority_beta=beta,
        q_network=DuelingQNetwork if dueling else None, gamma=gamma, hidden=hidden, lr=lr,
        final_lr=None, batch_size=batch_size, buffer_size=buffer_size,
        learning_starts=learning_starts if replay else batch_size, train_freq=1,
        gradient_steps=1, target_update=target_update, tau=1.0,
        exploration_fraction=exploration_fraction, final_epsilon=final_epsilon,
        loss="huber", max_grad_norm=max_grad_norm, threads=1, callback=evaluation,
        callback_every=eval_every)
    return {"evals": evals, "q_probe": q_probe,
            "returns": [float(r) for r in trained.history["return"]],
            "cpu": time.process_time() - cpu0}


def start_states(env_id: str, n: int = 64, seed: int = 123) -> np.ndarray:
    """``n`` start observations of ``env_id`` (resets seeded ``seed``, ``seed + 1``, ...)."""
    env = gym.make(env_id)
    return np.stack([env.reset(seed=seed + i)[0] for i in range(n)]).astype(np.float32)


def run(variants=tuple(VARIANTS), seeds=range(3), *, env_id: str = "CartPole-v1",
        n_steps: int = 15_000, eval_every: int = 1000, **overrides) -> dict:
    """Every variant on every seed: {variant: [result of :func:`train` per seed]}."""
    settings = {**SETTINGS, **overrides}
    probe = start_states(env_id)
    out: dict[str, list] = {}
    for name in variants:
        out[name] = []
        for k in seeds:
            rng = np.random.default_rng(np.random.SeedSequence(k))
            out[name].append(train(gym.make(env_id), n_steps=n_steps, rng=rng,
                                   eval_every=eval_every, eval_seed=10_000 + k, probe=probe,
                                   **settings, **VARIANTS[name]))
    return out


def summary(results: dict, last: int = 3) -> list[dict]:
    """One row per variant: the greedy return averaged over the last ``last`` evaluations
    of each seed (mean and per seed), the largest probe :math:`\\max_a Q` of any evaluation
    and seed, and the CPU seconds per run (median)."""
    rows = []
    for name, runs in results.items():
        finals = [float(np.mean([s for _, s in r["evals"][-last:]])) for r in runs]
        rows.append({"variant": name, "final_mean": float(np.mean(finals)), "finals": finals,
                     "q_max": max(max(q for _, q in r["q_probe"]) for r in runs),
                     "cpu_median": float(np.median([r["cpu"] for r in runs]))})
    return rows


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=os.path.dirname(__file__)).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    p.add_argument("--steps", type=int, default=15_000, help="environment steps per run")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--out", help="write the results (JSON) to this file")
    a = p.parse_args(argv)
    t0, load0 = time.time(), os.getloadavg()[0]
    results = run(a.variants, range(a.seeds), n_steps=a.steps)
    rows = summary(results)
    print(f"| variant | greedy return, last 3 evaluations (mean of {a.seeds} seeds) | per seed"
          " | largest mean max_a Q on 64 start states | CPU s per run (median) |")
    print("|---|---:|---|---:|---:|")
    for r in rows:
        print(f"| {r['variant']} | {r['final_mean']:.0f} | "
              f"{' '.join(f'{v:.0f}' for v in r['finals'])} | {r['q_max']:.1f} | "
              f"{r['cpu_median']:.1f} |")
    if a.out:
        record = {"command": "python -m rl101.bench.dqn_ablation " + " ".join(
                      sys.argv[1:] if argv is None else argv),
                  "env": "CartPole-v1", "seeds": list(range(a.seeds)), "n_steps": a.steps,
                  "settings": SETTINGS, "commit": _git_commit(),
                  "date": datetime.datetime.now(datetime.timezone.utc).isoformat(
                      timespec="seconds"),
                  "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch "
                             f"{torch.__version__}, 1 thread",
                  "load": [round(load0, 1), round(os.getloadavg()[0], 1)],
                  "wall_seconds": round(time.time() - t0, 1),
                  "summary": rows, "results": results}
        with open(a.out, "w") as f:
            json.dump(record, f)


if __name__ == "__main__":
    main()
