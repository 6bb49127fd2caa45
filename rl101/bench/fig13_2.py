r"""Sutton & Barto's figure 13.2 on the short corridor, recorded as JSON for chapter 9's page.

    python -m rl101.bench.fig13_2 [--runs 100] [--episodes 1000] [--out book/data/fig13-2.json]

REINFORCE at :math:`\alpha = 2^{-13}` against REINFORCE with a learned constant baseline at
:math:`\alpha_\theta = 2^{-9}`, :math:`\alpha_w = 2^{-6}` (Sutton & Barto, sections 13.3-13.4,
figure 13.2), :math:`\gamma = 1`, every run starting from the :math:`\epsilon`-greedy-left
policy :math:`\theta_0 = (0, \ln 19)` (:math:`P(\text{right}) = 0.05`, :math:`v \approx -82`),
:math:`\theta` (and :math:`w`) updated **at every step** of the episode as in the book's boxes,
episodes cut at 1,000 steps. :func:`reinforce_per_step` is built from rl101's tested units only:
:func:`rl101.pg.softmax` for the policy that plays the episode, :func:`rl101.pg.returns_to_go`
for :math:`\zeta_t` and the batched :func:`rl101.pg.grad_log_softmax_linear` (one
:math:`\theta` per run) for :math:`\nabla_\theta \log \pi(a_t \mid x_t, \theta)`; all runs of a
learner advance together, drawing from one ``np.random.default_rng(seed)`` (seeds 132 and 133).

The file holds the command, seeds, settings, commit, date, machine, load, CPU seconds, each
learner's mean return per episode and its standard error over runs, and the table chapter 9
prints (mean returns over episode windows, the first episode whose 10-episode mean is above
-15). Every run's returns are stored too when runs x episodes is at most 20,000.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

import numpy as np

from rl101 import pg
from rl101.envs import corridor

#: theta_0 = (0, ln 19): P(right) = 0.05, the epsilon-greedy-left policy of example 13.1
THETA_LEFT = np.array([0.0, np.log(19.0)])

#: the two learners of figure 13.2: (key, label, alpha_theta, alpha_w or None, seed)
LEARNERS = (
    ("reinforce", r"REINFORCE, $\alpha = 2^{-13}$", 2.0**-13, None, 132),
    ("baseline", r"with baseline, $\alpha_\theta = 2^{-9}$, $\alpha_w = 2^{-6}$",
     2.0**-9, 2.0**-6, 133),
)

#: the page's table: mean return over these episode windows (1-based, inclusive)
WINDOWS = ((1, 10), (101, 200), (491, 500), (991, 1000))


def reinforce_per_step(n_runs: int, n_episodes: int, alpha: float, rng: np.random.Generator,
                       alpha_w: float | None = None, max_steps: int = 1000) -> np.ndarray:
    """Sutton & Barto's REINFORCE box (section 13.3; with ``alpha_w``, the box of section 13.4
    with a constant baseline w), ``n_runs`` runs at once -> returns (n_runs, n_episodes)."""
    mdp = corridor.short_corridor()
    F = corridor.CORRIDOR_FEATURES                      # (A, d): the same in every cell
    cdf, reward = np.cumsum(mdp.dense_P(), axis=2), mdp.dense_R()
    theta, w = np.tile(THETA_LEFT, (n_runs, 1)), np.zeros(n_runs)
    returns = np.zeros((n_runs, n_episodes))
    for k in range(n_episodes):
        # generate an episode with pi(. | ., theta), theta fixed while it is played
        p_right = pg.softmax(theta @ F.T)[:, 1]
        x, alive = np.zeros(n_runs, int), np.ones(n_runs, bool)
        acts, rews, masks = [], [], []
        while alive.any() and len(rews) < max_steps:
            a = (rng.random(n_runs) < p_right).astype(int)
            x2 = (cdf[x, a] < rng.random((n_runs, 1))).sum(axis=1)     # sample P(x' | x, a)
            acts.append(a), rews.append(reward[x, a, x2] * alive), masks.append(alive.copy())
            x = np.where(alive, x2, x)
            alive &= ~mdp.terminal[x]
        rews, masks = np.array(rews), np.array(masks)
        G = np.stack([pg.returns_to_go(rews[:, r], 1.0) for r in range(n_runs)], axis=1)
        returns[:, k] = rews.sum(axis=0)
        for t in range(len(rews)):                      # one update per step (gamma = 1)
            elig = pg.grad_log_softmax_linear(theta, F, acts[t])        # (n_runs, d)
            delta = G[t] if alpha_w is None else G[t] - w
            if alpha_w is not None:
                w = w + alpha_w * delta * masks[t]
            theta = theta + alpha * (delta * masks[t])[:, None] * elig
    return returns


def summary(returns: np.ndarray) -> dict:
    """Per-episode mean and standard error over runs, and the page's table numbers."""
    n_runs, n_episodes = returns.shape
    mean = returns.mean(axis=0)
    se = returns.std(axis=0, ddof=1) / np.sqrt(n_runs) if n_runs > 1 else np.zeros(n_episodes)
    smooth = np.convolve(mean, np.ones(10) / 10, "valid")
    above = smooth > -15
    windows = {f"{a}-{b}": round(float(returns[:, a - 1:b].mean()), 2)
               for a, b in WINDOWS if b <= n_episodes}
    return {"mean": np.round(mean, 3).tolist(), "se": np.round(se, 3).tolist(),
            "windows": windows,
            "first_above_-15": int(np.argmax(above)) + 1 if above.any() else None}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--out", default="book/data/fig13-2.json")
    a = p.parse_args(argv)
    from rl101.bench.dqn_ablation import _git_commit
    load0 = os.getloadavg()[0]
    learners = {}
    for key, label, alpha, alpha_w, seed in LEARNERS:
        c0, t0 = time.process_time(), time.perf_counter()
        ret = reinforce_per_step(a.runs, a.episodes, alpha, np.random.default_rng(seed),
                                 alpha_w=alpha_w)
        entry = {"label": label, "alpha_theta": alpha, "alpha_w": alpha_w, "seed": seed,
                 **summary(ret), "cpu": round(time.process_time() - c0, 1),
                 "seconds": round(time.perf_counter() - t0, 1)}
        if ret.size <= 20_000:
            entry["returns"] = ret.tolist()
        learners[key] = entry
        print(key, entry["windows"], entry["first_above_-15"], entry["cpu"], "CPU-s", flush=True)
    doc = {"command": "python -m rl101.bench.fig13_2 " + " ".join(
               sys.argv[1:] if argv is None else argv),
           "env": "short corridor (rl101.envs.corridor, Sutton & Barto example 13.1)",
           "runs": a.runs, "episodes": a.episodes, "max_steps": 1000, "gamma": 1.0,
           "theta0": THETA_LEFT.tolist(), "seeds": [s for *_, s in LEARNERS],
           "rng": "np.random.default_rng(seed), one per learner, all runs drawn together",
           "commit": _git_commit(),
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, numpy {np.__version__}",
           "load": [round(load0, 1), round(os.getloadavg()[0], 1)],
           "cpu": round(sum(v["cpu"] for v in learners.values()), 1),
           "learners": learners}
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
