"""Tests of rl101.fa (function approximation) and rl101.envs.approx (the 1000-state walk,
Baird's counterexample, vectorised Mountain Car)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from rl101 import envs, fa
from rl101.dp import policy_evaluation, value_iteration_sweeps
from rl101.envs import approx
from rl101.mdp import random_mdp
from rl101.td import collect_episodes, model_based_mdp, td0, td0_update
from rl101.testing import mdps, seeds


def rngs(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# -- feature maps --------------------------------------------------------------------------
def test_one_hot_and_aggregation():
    assert_array_equal(fa.OneHot(4)([0, 3]), [[1, 0, 0, 0], [0, 0, 0, 1]])
    with pytest.raises(ValueError, match="0..3"):
        fa.OneHot(4)(4)
    agg = fa.StateAggregation(1, 1001, 10)
    assert_array_equal(agg.group([0, 1, 100, 101, 1000, 1001]), [-1, 0, 0, 1, 9, -1])
    X = agg(np.arange(1002))
    assert X.shape == (1002, 10)
    assert_array_equal(X.sum(axis=0), np.full(10, 100))  # 100 states per group
    assert_array_equal(X[[0, 1001]], 0)                    # the terminal ends: no feature


def test_rbf():
    rbf = fa.RBF(np.array([[0.0, 0.0], [1.0, 2.0]]), sigma=[1.0, 2.0])
    x = rbf(np.array([[1.0, 2.0], [0.0, 0.0]]))
    assert_allclose(x, [[np.exp(-0.5 * (1 + 1)), 1.0], [1.0, np.exp(-0.5 * (1 + 1))]])
    assert fa.RBF(np.linspace(0, 1, 5), 0.2)(np.array([0.3, 0.9])).shape == (2, 5)


def tiles3_style(tiling: int, n_tilings: int, point, low, high, n_tiles) -> tuple:
    """Sutton's tiles3 coordinates of one tiling (no hashing): the reference partition."""
    q = [int(np.floor((p - lo) / (hi - lo) * n * n_tilings)) for p, lo, hi, n
         in zip(point, low, high, n_tiles, strict=True)]
    coords, b = [tiling], tiling
    for qi in q:
        coords.append((qi + b) // n_tilings)
        b += tiling * 2
    return tuple(coords)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n_tilings=st.sampled_from([1, 2, 4, 8]), K=st.integers(1, 3),
       n=st.integers(1, 6))
def test_tile_coder_properties(seed, n_tilings, K, n):
    rng = np.random.default_rng(seed)
    low = rng.uniform(-2, 0, K)
    high = low + rng.uniform(0.5, 3, K)
    tc = fa.TileCoder(low, high, n, n_tilings)
    assert tc.n_features == n_tilings * (n + 1) ** K
    pts = rng.uniform(low - 0.5, high + 0.5, size=(200, K))
    pts[:5] = high          # the upper edge
    pts[5:10] = low
    idx = tc.active(pts)
    assert idx.shape == (200, n_tilings)
    # exactly one active tile per tiling, inside that tiling's block of features
    assert_array_equal(idx // tc.per_tiling, np.broadcast_to(np.arange(n_tilings), idx.shape))
    assert idx.min() >= 0 and idx.max() < tc.n_features
    x = tc(pts)
    assert_array_equal(x.sum(axis=1), n_tilings)
    assert_array_equal(np.sort(np.flatnonzero(x[0])), np.sort(idx[0]))
    # out-of-box points are coded like their projection onto the box
    assert_array_equal(idx, tc.active(np.clip(pts, low, high)))
    # the same partition as tiles3 (the asymmetric offsets 1, 3, 5, ...), inside the box
    inside = np.clip(pts, low, high - 1e-9 * (high - low))
    mine = tc.active(inside)
    for t in range(n_tilings):
        ref = [tiles3_style(t, n_tilings, p, low, high, [n] * K) for p in inside[:40]]
        for i in range(40):
            for j in range(i + 1, 40):
                assert (mine[i, t] == mine[j, t]) == (ref[i] == ref[j])


def test_tile_coder_generalises_and_hashes():
    tc = fa.TileCoder([0.0], [1.0], 4, 8)
    base = tc.active([0.5])
    shared = [np.sum(tc.active([0.5 + d]) == base) for d in (0.0, 0.01, 0.05, 0.1, 0.3)]
    assert shared[0] == 8 and shared[-1] == 0
    assert all(a >= b for a, b in zip(shared, shared[1:], strict=False))
    # one tiling with uniform offsets = state aggregation into n + 1 cells
    one = fa.TileCoder([0.0], [1.0], 5, 1)
    assert_array_equal(one.active(np.array([0.0, 0.19, 0.2, 0.99, 1.0]))[:, 0], [0, 0, 1, 4, 5])
    hashed = fa.TileCoder([0.0, 0.0], [1.0, 1.0], 8, 8, hash_size=64)
    h = hashed.active(np.random.default_rng(0).random((100, 2)))
    assert hashed.n_features == 64 and h.min() >= 0 and h.max() < 64
    with pytest.raises(ValueError, match="low < high"):
        fa.TileCoder([1.0], [0.0], 4, 2)


# -- semi-gradient TD(0) -------------------------------------------------------------------
def test_semi_gradient_update_matches_tabular():
    """One-hot features: the semi-gradient update is td0_update (the Lecture 13 deck's numbers)."""
    X = np.eye(5)
    V = np.array([0.0, 0.0, 0.0, 8.0, 0.0])
    w = fa.semi_gradient_td0_update(V, X[1], -2.0, X[2], False, alpha=0.5, gamma=1.0)
    assert_allclose(w, [0, -1, 0, 8, 0])
    w = fa.semi_gradient_td0_update(w, X[2], -2.0, X[3], False, alpha=0.5, gamma=1.0)
    assert_allclose(w, [0, -1, 3, 8, 0])
    rng = np.random.default_rng(1)
    for _ in range(50):
        V = rng.normal(size=5)
        s, s2 = rng.integers(5, size=2)
        r, done = rng.normal(), bool(rng.random() < 0.3)
        assert_allclose(
            fa.semi_gradient_td0_update(V, X[s], r, X[s2], done, alpha=0.3, gamma=0.9),
            td0_update(V, int(s), r, int(s2), done, alpha=0.3, gamma=0.9), atol=1e-12)
    # no bootstrap through a terminal: the next features do not matter when done
    x = rng.normal(size=3)
    w0 = rng.normal(size=3)
    a = fa.semi_gradient_td0_update(w0, x, 1.0, rng.normal(size=3), True, alpha=0.1, gamma=0.9)
    assert_allclose(a, w0 + 0.1 * (1.0 - w0 @ x) * x)
    with pytest.raises(ValueError, match="same shape"):
        fa.semi_gradient_td0_update(w0, x, 1.0, np.ones(2), False, alpha=0.1, gamma=0.9)


@pytest.mark.parametrize("feature_kind", ["onehot", "matrix"])
def test_semi_gradient_td0_equals_tabular_td0(feature_kind):
    """Same seed, same trajectories: TD(0) on an env == semi-gradient TD(0) with one-hot
    features on the episodes collected with that seed (both fast and dense paths)."""
    mdp = random_mdp(6, 2, np.random.default_rng(3), gamma=0.9, n_terminal=1)
    pi = np.array([0, 1, 1, 0, 1, 0])
    V = td0(envs.make_env(mdp), pi, n_episodes=40, gamma=0.9, alpha=0.2,
            rng=np.random.default_rng(7))
    eps = collect_episodes(envs.make_env(mdp), pi, n_episodes=40, rng=np.random.default_rng(7))
    feats = fa.OneHot(6) if feature_kind == "onehot" else np.eye(6)
    w = fa.semi_gradient_td0(eps, feats, gamma=0.9, alpha=0.2)
    assert_allclose(w, V, atol=1e-12)


def _tabular_n_step_td(episodes, n_states, *, n, gamma, alpha):
    """Sutton & Barto's n-step TD box (section 7.1), literally: at time t, update the state of
    time tau = t - n + 1 with G = sum_{i=tau+1}^{min(tau+n, T)} gamma^(i-tau-1) R_i (+ the
    bootstrap gamma^n V(S_{tau+n}) if tau + n < T), until tau = T - 1."""
    V = np.zeros(n_states)
    for ep in episodes:
        S = [tr[0] for tr in ep] + [ep[-1][3]]
        Rw = [0.0] + [tr[2] for tr in ep]          # Rw[i] = R_i (S&B's indexing)
        T, t = len(ep), 0
        while True:
            tau = t - n + 1
            if tau >= 0:
                G = sum(gamma ** (i - tau - 1) * Rw[i] for i in range(tau + 1, min(tau + n, T) + 1))
                if tau + n < T:
                    G += gamma ** n * V[S[tau + n]]
                V[S[tau]] += alpha * (G - V[S[tau]])
            if tau == T - 1:
                break
            t += 1
    return V


@pytest.mark.parametrize("n", [1, 2, 3, 8, 50])
def test_n_step_semi_gradient_td_one_hot_is_tabular_n_step_td(n):
    """With one-hot features n-step semi-gradient TD is Sutton & Barto's tabular n-step TD
    (an independent literal implementation above), on episodes of a random MDP with a
    terminal state, gamma < 1; the dense-matrix path agrees."""
    mdp = random_mdp(6, 2, np.random.default_rng(3), gamma=0.9, n_terminal=1)
    pi = np.array([0, 1, 1, 0, 1, 0])
    eps = collect_episodes(envs.make_env(mdp), pi, n_episodes=30, rng=np.random.default_rng(5))
    expected = _tabular_n_step_td(eps, 6, n=n, gamma=0.9, alpha=0.2)
    assert_allclose(fa.n_step_semi_gradient_td(eps, fa.OneHot(6), n=n, gamma=0.9, alpha=0.2),
                    expected, atol=1e-12)
    assert_allclose(fa.n_step_semi_gradient_td(eps, np.eye(6), n=n, gamma=0.9, alpha=0.2),
                    expected, atol=1e-12)


def test_n_step_semi_gradient_td_with_n_1_is_td0():
    """n = 1 is semi-gradient TD(0), with aggregation and with a dense random feature matrix,
    including a last episode cut by a time limit (it bootstraps)."""
    batch = approx.walk1000_transitions(20, np.random.default_rng(4))
    agg = fa.StateAggregation(1, 1001, 20)
    assert_allclose(fa.n_step_semi_gradient_td(batch, agg, n=1, gamma=1.0, alpha=0.01),
                    fa.semi_gradient_td0(batch, agg, gamma=1.0, alpha=0.01), atol=1e-12)
    Phi = np.random.default_rng(0).random((1002, 5))
    cut = batch._replace(terminated=batch.terminated.copy())
    cut.terminated[-1] = False                    # the last episode is truncated
    assert_allclose(fa.n_step_semi_gradient_td(cut, Phi, n=1, gamma=0.95, alpha=0.003),
                    fa.semi_gradient_td0(cut, Phi, gamma=0.95, alpha=0.003), atol=1e-10)


@pytest.mark.parametrize("n", [1, 4, 64])
def test_n_step_td_runs_equals_one_run_at_a_time(n):
    """The vectorised version (runs x step sizes) equals the sequential one, learner by
    learner, on the 1000-state walk (aggregation: fast path) and with dense features; the
    callback sees every episode."""
    rng = np.random.default_rng(11)
    runs = [approx.walk1000_transitions(3, r) for r in rngs(12, 4)]
    alphas = np.array([0.0, 0.1, 0.4])
    seen = []
    for feats in (fa.StateAggregation(1, 1001, 20), rng.random((1002, 3)) * 0.3):
        W = fa.n_step_semi_gradient_td_runs(runs, feats, n=n, gamma=0.97, alpha=alphas,
                                            callback=lambda e, W: seen.append(e))
        assert W.shape[:2] == (3, 4)
        for k, a in enumerate(alphas):
            for r, b in enumerate(runs):
                assert_allclose(W[k, r], fa.n_step_semi_gradient_td(b, feats, n=n, gamma=0.97,
                                                                    alpha=a), atol=1e-10)
    assert seen == [0, 1, 2, 0, 1, 2]
    with pytest.raises(ValueError, match="same number of episodes"):
        fa.n_step_semi_gradient_td_runs([runs[0], approx.walk1000_transitions(2, rng)],
                                        fa.StateAggregation(1, 1001, 20), n=2, gamma=1.0,
                                        alpha=0.1)


def test_gradient_mc_and_td_on_the_1000_state_walk():
    """Sutton & Barto figures 9.1 and 9.2 (shortened to 2000 episodes): with 10 groups
    gradient MC (alpha = 1e-3) approaches the mu-weighted group means of v (its
    least-squares limit), semi-gradient TD(0) (alpha = 3e-3) and LSTD the TD fixed point,
    which is flatter. Seeded; RMS errors seen over 6-8 seeds: MC 0.025-0.17, TD 0.04-0.06,
    LSTD 0.006-0.043; the tolerances sit above those."""
    walk = approx.random_walk_1000()
    pi = np.zeros(1002, dtype=int)
    truth = policy_evaluation(walk, pi)
    assert_allclose(truth[[1, 500, 1000]], [-0.92, 0.0, 0.92], atol=0.02)
    agg = fa.StateAggregation(1, 1001, 10)
    mu = fa.on_policy_distribution(walk, pi)
    g = agg.group(np.arange(1002))
    mc_limit = np.array([np.average(truth[g == k], weights=mu[g == k]) for k in range(10)])
    td_limit = fa.td_fixed_point(walk, pi, agg(np.arange(1002)))
    assert_allclose(td_limit[[0, 4, 9]], [-0.69, 0.0, 0.73], atol=0.01)
    assert np.all(np.abs(td_limit[[0, 9]]) < np.abs(mc_limit[[0, 9]]))

    batch = approx.walk1000_transitions(2000, np.random.default_rng(9))
    w_mc = fa.gradient_mc(batch, agg, gamma=1.0, alpha=1e-3)
    w_td = fa.semi_gradient_td0(batch, agg, gamma=1.0, alpha=3e-3)
    rms = lambda u, v: float(np.sqrt(np.mean((u - v) ** 2)))  # noqa: E731
    assert rms(w_mc, mc_limit) < 0.2
    assert rms(w_td, td_limit) < 0.1
    assert rms(fa.lstd(batch, agg, gamma=1.0), td_limit) < 0.08


def test_gradient_mc_aggregation_is_exponential_smoothing():
    """With one active feature per state, gradient MC is w_g <- w_g + alpha (G - w_g) on each
    visit of group g: an exponentially weighted mean of its returns (checked in closed
    form); the fast path and the dense path agree."""
    batch = approx.walk1000_transitions(30, np.random.default_rng(1))
    agg = fa.StateAggregation(1, 1001, 5)
    alpha = 0.01
    w = fa.gradient_mc(batch, agg, gamma=1.0, alpha=alpha, w0=np.full(5, 0.3))
    G = np.cumsum(batch.r[::-1])[::-1]  # one terminal reward per episode, gamma = 1
    ends = np.flatnonzero(batch.end)
    starts = np.r_[0, ends[:-1] + 1]
    G = np.concatenate([np.full(e - s0 + 1, batch.r[e]) for s0, e in zip(starts, ends,
                                                                           strict=True)])
    for k in range(5):
        Gk = G[agg.group(batch.s) == k]
        n = Gk.size
        expected = 0.3 * (1 - alpha) ** n + alpha * np.sum((1 - alpha) ** (n - 1 - np.arange(n))
                                                            * Gk)
        assert_allclose(w[k], expected, rtol=1e-10)
    dense = fa.gradient_mc(batch, agg(np.arange(1002)), gamma=1.0, alpha=alpha,
                           w0=np.full(5, 0.3))
    assert_allclose(dense, w, rtol=1e-10)
    dense_td = fa.semi_gradient_td0(batch, agg(np.arange(1002)), gamma=1.0, alpha=alpha)
    assert_allclose(dense_td, fa.semi_gradient_td0(batch, agg, gamma=1.0, alpha=alpha),
                    rtol=1e-10)


def test_walk1000_transitions_law():
    mdp = approx.random_walk_1000()
    batch = approx.walk1000_transitions(400, np.random.default_rng(2))
    P = mdp.dense_P()[:, 0]
    assert np.all(P[batch.s, batch.s2] > 0)
    assert_array_equal(batch.r, mdp.dense_R()[batch.s, 0, batch.s2])
    assert batch.end.sum() == 400 and np.all(batch.terminated == batch.end)
    starts = np.r_[0, np.flatnonzero(batch.end)[:-1] + 1]
    assert np.all(batch.s[starts] == 500)
    assert 70 < len(batch.r) / 400 < 100  # about 84 steps per episode
    env = gym.make("rl101/RandomWalk1000-v0")
    s, _ = env.reset(seed=0)
    assert s == 500 and env.observation_space.n == 1002


# -- LSTD and the TD fixed point -----------------------------------------------------------
def _episodes(mdp, n, seed):
    A = mdp.shape[1]
    policy = np.full((mdp.shape[0], A), 1.0 / A)
    return collect_episodes(envs.make_env(mdp), policy, n_episodes=n,
                            rng=np.random.default_rng(seed))


def test_lstd_one_hot_is_certainty_equivalence_and_order_free():
    mdp = random_mdp(7, 1, np.random.default_rng(5), gamma=0.9, n_terminal=2)
    eps = _episodes(mdp, 30, 11)
    batch = fa.from_episodes(eps)
    w = fa.lstd(batch, fa.OneHot(7), gamma=0.9)
    model = model_based_mdp([[t[:4] for t in ep] for ep in eps], 7, 1, gamma=0.9,
                            terminal=mdp.terminal)
    V = policy_evaluation(model, np.zeros(7, dtype=int))
    seen = np.zeros(7, dtype=bool)
    seen[batch.s] = True
    assert seen.sum() >= 4
    assert_allclose(w[seen], V[seen], atol=1e-9)
    perm = np.random.default_rng(0).permutation(len(batch.r))
    shuffled = fa.Transitions(*(np.asarray(f)[perm] for f in batch))
    assert_allclose(fa.lstd(shuffled, fa.OneHot(7), gamma=0.9), w, atol=1e-9)
    # a dense random feature matrix: order-free as well
    Phi = np.random.default_rng(1).normal(size=(7, 3))
    assert_allclose(fa.lstd(shuffled, Phi, gamma=0.9), fa.lstd(batch, Phi, gamma=0.9),
                    atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(mdp=mdps(min_states=2, max_states=7, max_actions=3, terminal=False,
                sparse=False), seed=seeds, d=st.integers(1, 4))
def test_td_fixed_point_solves_projected_bellman_and_equals_lstd(mdp, seed, d):
    """On-policy: w_TD = LSTD of the expected batch, Phi w_TD = Pi T(Phi w_TD), and the
    expected semi-gradient TD update vanishes there."""
    S, A = mdp.shape
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(S, min(d, S)))
    policy = rng.dirichlet(np.ones(A), size=S)
    mu = fa.on_policy_distribution(mdp, policy)
    assert_allclose(mu @ np.einsum("sa,sat->st", policy, mdp.dense_P()), mu, atol=1e-10)
    w = fa.td_fixed_point(mdp, policy, Phi)
    # the expected batch: state s with weight mu(s) pi(a|s) P(s, a, s')
    batch, p = fa.mdp_transitions(mdp)
    rho = p * mu[batch.s] * policy[batch.s, batch.a]
    assert_allclose(fa.lstd(batch, Phi, gamma=mdp.gamma, weights=rho), w, atol=1e-7)
    P_pi = np.einsum("sa,sat->st", policy, mdp.dense_P())
    r_pi = np.einsum("sa,sat,sat->s", policy, mdp.dense_P(), mdp.dense_R())
    v = Phi @ w
    if np.linalg.matrix_rank(Phi.T @ (mu[:, None] * Phi)) == Phi.shape[1]:
        assert_allclose(fa.project(r_pi + mdp.gamma * P_pi @ v, Phi, mu), v, atol=1e-7)
    step = next(fa.expected_td_iterates(mdp, policy, Phi, alpha=0.1, mu=mu, w0=w))
    assert_allclose(step, w, atol=1e-7)


def test_expected_and_sampled_semi_gradient_td_converge_to_lstd():
    mdp = random_mdp(6, 2, np.random.default_rng(8), gamma=0.8)
    policy = np.full((6, 2), 0.5)
    Phi = np.random.default_rng(2).normal(size=(6, 3))
    w_star = fa.td_fixed_point(mdp, policy, Phi)
    it = fa.expected_td_iterates(mdp, policy, Phi, alpha=0.5)
    for _ in range(5000):
        w = next(it)
    assert_allclose(w, w_star, atol=1e-6)
    # on a long trajectory, sampled semi-gradient TD(0) with a small step ends near LSTD
    ep = collect_episodes(envs.make_env(mdp), policy, n_episodes=1, max_steps=20_000,
                          rng=np.random.default_rng(4))
    batch = fa.from_episodes(ep)
    w_lstd = fa.lstd(batch, Phi, gamma=0.8)
    assert_allclose(w_lstd, w_star, atol=0.15)
    w_td = fa.semi_gradient_td0(batch, Phi, gamma=0.8, alpha=0.005)
    assert_allclose(w_td, w_lstd, atol=0.15)


def test_project():
    Phi = np.array([[1.0], [1.0], [1.0]])
    assert_allclose(fa.project([0.0, 3.0, 6.0], Phi, [1, 1, 1]), [3, 3, 3])
    assert_allclose(fa.project([0.0, 3.0, 6.0], Phi, [2, 1, 0]), [1, 1, 1])
    v = np.array([1.0, -2.0, 0.5])
    assert_allclose(fa.project(v, np.eye(3), [0.2, 0.3, 0.5]), v)


# -- least-squares Q-iteration = value iteration with one-hot features ---------------------
@settings(max_examples=25, deadline=None)
@given(mdp=mdps(max_states=6, max_actions=3, sparse=False), k=st.integers(1, 6))
def test_least_squares_q_iteration_one_hot_is_value_iteration(mdp, k):
    S, A = mdp.shape
    batch, p = fa.mdp_transitions(mdp)
    res = fa.least_squares_q_iteration(batch, fa.OneHot(S), n_actions=A, gamma=mdp.gamma,
                                       n_iter=k, weights=p)
    sweeps = value_iteration_sweeps(mdp)
    for _ in range(k):
        V, _ = next(sweeps)
    assert_allclose(res.theta.T.max(axis=1), V, atol=1e-9)   # theta (A, S): Q_k(s, a)
    assert res.info["n_iter"] == k


def test_approximate_q_iteration_alpha_and_stopping():
    mdp = random_mdp(5, 2, np.random.default_rng(0), gamma=0.7)
    batch, p = fa.mdp_transitions(mdp)
    full = fa.least_squares_q_iteration(batch, np.eye(5), n_actions=2, gamma=0.7, n_iter=200,
                                        weights=p, tol=1e-10)
    assert full.info["n_iter"] < 200 and full.info["deltas"][-1] < 1e-10
    half = fa.approximate_q_iteration(batch, np.eye(5), n_actions=2, gamma=0.7, n_iter=400,
                                      alpha=0.5, weights=p, keep_history=True)
    assert_allclose(half.theta, full.theta, atol=1e-8)  # same fixed point, Q*
    one = fa.approximate_q_iteration(batch, np.eye(5), n_actions=2, gamma=0.7, n_iter=1,
                                     alpha=0.5, weights=p)
    assert_allclose(one.theta, 0.5 * fa.least_squares_q_iteration(
        batch, np.eye(5), n_actions=2, gamma=0.7, n_iter=1, weights=p).theta)
    with pytest.raises(ValueError, match="alpha"):
        fa.approximate_q_iteration(batch, np.eye(5), n_actions=2, gamma=0.7, n_iter=1,
                                   alpha=0.0)


def test_fitted_q_iteration_on_a_chain():
    """Extra-trees FQI on a 1-D chain (go right to the goal) finds the greedy policy."""
    rng = np.random.default_rng(0)
    s = rng.integers(0, 10, 400)
    a = rng.integers(0, 2, 400)
    s2 = np.clip(s + np.where(a == 1, 1, -1), 0, 9)
    term = s2 == 9
    batch = fa.Transitions(s.astype(float), a, term * 1.0, s2.astype(float), term, term)
    q = fa.fitted_q_iteration(batch, n_actions=2, gamma=0.9, n_iter=12, rng=rng,
                              n_estimators=10)
    Q = q.predict(np.arange(9.0))
    assert_array_equal(Q.argmax(axis=1), 1)
    assert_allclose(Q[:, 1], 0.9 ** np.arange(8, -1, -1), atol=0.05)
    assert q.act([3.0]) == 1 and len(q.info["deltas"]) == 12


# -- Baird's counterexample ----------------------------------------------------------------
def test_baird_semi_gradient_diverges_tdc_does_not():
    pb = approx.baird()
    assert_allclose(pb.features @ np.zeros(8), 0)
    assert_allclose(pb.behaviour @ np.ones(2), 1)
    mu = fa.on_policy_distribution(pb.mdp, pb.behaviour)
    assert_allclose(mu, np.full(7, 1 / 7), atol=1e-12)  # the behaviour's next state: uniform
    w_td = fa.off_policy_td(pb.mdp, pb.features, pb.behaviour, pb.target, n_steps=1000,
                            alpha=0.01, rng=np.random.default_rng(0), w0=pb.w0)
    w_tdc = fa.tdc(pb.mdp, pb.features, pb.behaviour, pb.target, n_steps=1000, alpha=0.005,
                   beta=0.05, rng=np.random.default_rng(0), w0=pb.w0)
    assert np.abs(w_td[-1]).max() > 100               # Sutton & Barto fig 11.2: w8 ~ 300
    assert np.abs(w_tdc).max() <= 10.0 + 1e-9         # never above its start
    # expected (DP) version: diverges off-policy (uniform mu, target "solid")
    it = fa.expected_td_iterates(pb.mdp, pb.target, pb.features, alpha=0.01, mu=mu, w0=pb.w0)
    norms = [np.abs(next(it)).max() for _ in range(1000)]
    assert norms[-1] > 100 and norms[-1] > norms[500]


def test_off_policy_checks_coverage():
    pb = approx.baird()
    with pytest.raises(ValueError, match="cover"):
        fa.off_policy_td(pb.mdp, pb.features, pb.target, pb.behaviour, n_steps=5, alpha=0.01,
                         rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        fa.tdc(pb.mdp, pb.features, pb.behaviour, pb.target, n_steps=5, alpha=0.01, beta=0.1,
               rng=0)


# -- Mountain Car --------------------------------------------------------------------------
def test_mountain_car_vec_matches_gymnasium():
    env = gym.make("MountainCar-v0").unwrapped
    env.reset(seed=3)
    cars = approx.MountainCarVec(1)
    cars.state[0] = env.state
    rng = np.random.default_rng(0)
    for _ in range(400):
        a = int(rng.integers(3))
        obs, r, term, _, _ = env.step(a)
        state, rv, done = cars.step([a])
        assert_allclose(state[0], env.state, atol=1e-15, rtol=1e-12)
        assert r == rv[0] and term == done[0]


def test_semi_gradient_sarsa_learns_mountain_car():
    """Gymnasium's env with the 200-step limit lifted; alpha = 0.5/8, 8 tilings."""
    env = gym.make("MountainCar-v0", max_episode_steps=20_000)
    tiles = fa.mountain_car_tiles()
    assert tiles.n_features == 648
    out = fa.semi_gradient_sarsa(env, tiles, n_episodes=8, alpha=0.5 / 8,
                                 rng=np.random.default_rng(1))
    L = out.history["length"]
    assert out.history["terminated"].all() and L[0] > 200   # the first episode is long
    assert L[-3:].mean() < 0.6 * L[0]


def test_mountain_car_sarsa_vectorised():
    res = fa.mountain_car_sarsa(n_runs=6, n_episodes=5, alpha=[0.5 / 8] * 3 + [0.1 / 8] * 3,
                                rng=np.random.default_rng(0), snapshot_episodes=(1, 5))
    assert res.steps.shape == (6, 5) and np.all(res.steps > 50)
    assert set(res.snapshots) == {1, 5} and res.snapshots[1].shape == (3, 648)
    assert res.steps[:3, -2:].mean() < res.steps[:3, 0].mean()
    assert res.steps[:3].sum() < res.steps[3:].sum()    # the larger step learns faster


# -- the benchmark's reference coder and its command line ----------------------------------
def test_bench_tiles3_partition_and_quick_run(capsys):
    from rl101.bench.tiles import Tiles3, main

    coder = fa.mountain_car_tiles()
    ref = Tiles3(coder.low, coder.high, 8, 8)
    pts = np.random.default_rng(3).uniform(coder.low, coder.high, size=(60, 2))
    mine = coder.active(pts)
    theirs = np.array([ref.tiles(p) for p in pts.tolist()])
    for t in range(8):  # same tiles, up to the numbering
        same_mine = mine[:, t, None] == mine[None, :, t]
        same_ref = theirs[:, t, None] == theirs[None, :, t]
        assert_array_equal(same_mine, same_ref)
    assert main(["--quick", "--repeat", "1", "--no-mountain-car"]) == 0
    out = capsys.readouterr().out
    assert "tiles3-style Python" in out and "ratio" in out
