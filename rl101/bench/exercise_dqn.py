"""How often does a correct answer to chapter 8's ``train_dqn`` exercise fail its optimality test?

The exercise's statement fixes the whole algorithm (network, initialisation, Adam at 3e-3, a
replay buffer of 5,000, minibatches of 64 drawn uniformly with replacement, the epsilon schedule
max(0.1, 1 - 0.9 t / (0.6 n_steps)), gradient steps from t + 1 >= 200, a hard target copy every
50 steps, ``terminated`` stored, reset on ``terminated or truncated``). It leaves only the order
of the random draws open, and that changes nothing in the law of a run: every correct answer
fails one run with the same probability p. The grading tests retry a failed run with new seeds,
so they fail a correct answer with probability p^k; this script measures p.

One run costs about 10 CPU seconds as the notebook writes it, too much for the hundreds of runs
a bound of 1e-6 needs. Here K runs go side by side: K networks in batched tensors (each run's
loss is its own minibatch mean, the runs' losses are summed, and since Adam is elementwise each
run's update is exactly its own), K environments stepped on the model that
:func:`rl101.mdp.from_gymnasium` (FrozenLake) or :func:`rl101.envs.gridworld` (the 4x3 book grid)
gives, with the time limit of 100 steps of the tests. A run fails when its greedy action is not
optimal (value iteration's Q*, any action among ties) in some non-terminal state: the tests'
criterion.

    python -m rl101.bench.exercise_dqn --task lake --steps 3000 --runs 400 --batch 100

prints one JSON line per batch and a summary (failures, Clopper-Pearson 95% upper bound on p,
and that bound to the power of the tests' number of tries).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _task(name: str):
    from rl101 import dp, envs

    if name == "lake":
        import gymnasium as gym

        from rl101.mdp import from_gymnasium

        mdp = from_gymnasium(gym.make("FrozenLake-v1", is_slippery=False), gamma=0.9)
    elif name == "book":
        mdp = envs.gridworld("book", noise=0.0, gamma=0.9)
    else:
        raise ValueError(f"unknown task {name!r}: 'lake' or 'book'")
    P, R = mdp.dense_P(), mdp.dense_R()
    if not np.all(P.max(axis=2) == 1.0):
        raise ValueError("the batched runs assume deterministic moves")
    q_star = dp.q_from_v(mdp, dp.value_iteration(mdp, tol=1e-10).V)
    return mdp, P.argmax(axis=2), R, q_star


def run_batch(task: str, n_steps: int, k: int, seed: int, limit: int = 100) -> dict:
    """K independent runs of the statement's DQN; per run, the non-optimal states at the end."""
    import torch

    torch.set_num_threads(1)
    mdp, nxt, R, q_star = _task(task)
    S, A = nxt.shape
    H, B, capacity = 64, 64, 5000
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(rng.integers(2**63)))

    def uniform(shape, fan_in):
        bound = 1.0 / fan_in**0.5
        return (torch.rand(shape, generator=gen) * 2 * bound - bound).requires_grad_()

    params = [uniform((k, S, H), S), uniform((k, 1, H), S), uniform((k, H, H), H),
              uniform((k, 1, H), H), uniform((k, H, A), H), uniform((k, 1, A), H)]
    target = [p.detach().clone() for p in params]
    opt = torch.optim.Adam(params, lr=3e-3)
    rows = torch.arange(k)[:, None]

    def q(ps, s):                       # s: (k, n) state indices -> (k, n, A)
        h = torch.relu(ps[0][rows, s] + ps[1])          # one-hot input: a row of W1
        h = torch.relu(torch.bmm(h, ps[2]) + ps[3])
        return torch.bmm(h, ps[4]) + ps[5]

    start = np.flatnonzero(mdp.initial)
    if start.size != 1:
        raise ValueError("the batched runs assume one start state")
    st = np.full(k, start[0])
    ep_len = np.zeros(k, dtype=int)
    buf_s = np.zeros((k, capacity), dtype=int)
    buf_a = np.zeros((k, capacity), dtype=int)
    buf_r = np.zeros((k, capacity), dtype=np.float32)
    buf_s2 = np.zeros((k, capacity), dtype=int)
    buf_d = np.zeros((k, capacity), dtype=np.float32)
    size = 0
    for t in range(n_steps):
        eps = max(0.1, 1.0 - 0.9 * t / (0.6 * n_steps))
        with torch.no_grad():
            greedy = q(params, torch.as_tensor(st)[:, None])[:, 0].argmax(dim=1).numpy()
        explore = rng.random(k) < eps
        a = np.where(explore, rng.integers(A, size=k), greedy)
        s2 = nxt[st, a]
        r = R[st, a, s2]
        terminated = mdp.terminal[s2]
        ep_len += 1
        truncated = ~terminated & (ep_len >= limit)
        i = t % capacity
        buf_s[:, i], buf_a[:, i], buf_r[:, i], buf_s2[:, i] = st, a, r, s2
        buf_d[:, i] = terminated
        size = min(size + 1, capacity)
        done = terminated | truncated
        st = np.where(done, start[0], s2)
        ep_len[done] = 0
        if t + 1 >= 200:
            idx = rng.integers(size, size=(k, B))
            s_b = torch.as_tensor(np.take_along_axis(buf_s, idx, 1))
            a_b = torch.as_tensor(np.take_along_axis(buf_a, idx, 1))
            with torch.no_grad():
                y = (torch.as_tensor(np.take_along_axis(buf_r, idx, 1)) + mdp.gamma
                     * (1.0 - torch.as_tensor(np.take_along_axis(buf_d, idx, 1)))
                     * q(target, torch.as_tensor(np.take_along_axis(buf_s2, idx, 1)))
                     .max(dim=2).values)
            q_sa = q(params, s_b).gather(2, a_b[..., None])[..., 0]
            loss = ((y - q_sa) ** 2).mean(dim=1).sum()   # each run: its own minibatch mean
            opt.zero_grad()
            loss.backward()
            opt.step()
        if (t + 1) % 50 == 0:
            target = [p.detach().clone() for p in params]
    with torch.no_grad():
        Q = q(params, torch.arange(S).repeat(k, 1)).numpy().astype(float)   # (k, S, A)
    live = np.flatnonzero(~mdp.terminal)
    pi = Q.argmax(axis=2)
    best = q_star.max(axis=1)
    bad = (q_star[np.arange(S), pi] < best - 1e-9)[:, live].sum(axis=1)
    err = np.abs(Q.max(axis=2) - best)[:, live].max(axis=1)
    return {"bad": bad.tolist(), "maxerr": np.round(err, 6).tolist()}


def upper_bound(failures: int, n: int, level: float = 0.95) -> float:
    """Clopper-Pearson upper confidence bound on a binomial rate."""
    from scipy.stats import beta

    return 1.0 if failures >= n else float(beta.ppf(level, failures + 1, n - failures))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=("lake", "book"), default="lake")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0, help="batch j uses seed + j")
    ap.add_argument("--tries", type=int, default=3)
    args = ap.parse_args(argv)
    bad, err, cpu = [], [], time.process_time()
    for j in range(-(-args.runs // args.batch)):
        k = min(args.batch, args.runs - j * args.batch)
        out = run_batch(args.task, args.steps, k, args.seed + j)
        bad += out["bad"]
        err += out["maxerr"]
        print(json.dumps({"batch": j, "seed": args.seed + j, "runs": k,
                          "failed": int(np.count_nonzero(out["bad"])),
                          "cpu_s": round(time.process_time() - cpu, 1)}), flush=True)
    fails = int(np.count_nonzero(bad))
    p_hi = upper_bound(fails, len(bad))
    failed_err = [e for b, e in zip(bad, err, strict=True) if b]
    print(json.dumps({
        "task": args.task, "steps": args.steps, "runs": len(bad), "failed": fails,
        "p_upper_95": p_hi, f"p_upper_95^{args.tries}": p_hi**args.tries,
        "maxerr_passed_max": max((e for b, e in zip(bad, err, strict=True) if not b), default=None),
        "maxerr_failed_min": min(failed_err, default=None),
        "bad_states_hist": np.bincount(bad).tolist(),
        "cpu_s": round(time.process_time() - cpu, 1)}), flush=True)


if __name__ == "__main__":
    main()
