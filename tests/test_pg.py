"""Tests of rl101.pg: the stable softmax, the softmax-linear eligibility vector (finite
differences, zero mean), returns-to-go, the REINFORCE update and loss (autograd against the
numpy gradient, detached baseline, entropy sign), the exact gradient of a finite MDP (against
finite differences of J) and an unbiased Monte Carlo estimate of it, the short corridor's
textbook values, the learners and the gradient-free searches."""

from __future__ import annotations

import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose

import rl101.envs  # noqa: F401  (registers rl101/ShortCorridor-v0)
from rl101 import ac, dp, pg
from rl101.envs import corridor
from rl101.mdp import MDP, random_mdp


def _random_phi(rng, S, A, d):
    return rng.normal(size=(S, A, d))


# -------------------------------------------------------------------------------------------
# softmax
# -------------------------------------------------------------------------------------------
def test_log_softmax_is_stable_and_matches_the_naive_formula():
    assert_allclose(pg.log_softmax([1000.0, 0.0]), [0.0, -1000.0], atol=1e-12)
    assert_allclose(pg.log_softmax([-1000.0, -1000.0]), np.log([0.5, 0.5]))
    assert_allclose(pg.softmax([1000.0, 1000.0, -1000.0]), [0.5, 0.5, 0.0], atol=1e-12)
    rng = np.random.default_rng(0)
    h = rng.normal(size=(5, 4))
    naive = np.log(np.exp(h) / np.exp(h).sum(axis=1, keepdims=True))
    assert_allclose(pg.log_softmax(h), naive, atol=1e-12)
    assert_allclose(pg.log_softmax(h + 123.0), naive, atol=1e-10)       # shift invariance
    assert_allclose(pg.log_softmax(h.T, axis=0), naive.T, atol=1e-12)
    assert_allclose(pg.log_softmax(h), torch.log_softmax(torch.tensor(h), -1).numpy(),
                    atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        pg.log_softmax([np.inf, 0.0])


def test_eligibility_vector_finite_differences_and_zero_mean():
    rng = np.random.default_rng(1)
    for _ in range(10):
        A, d = int(rng.integers(2, 5)), int(rng.integers(1, 6))
        theta, phi = rng.normal(size=d), rng.normal(size=(A, d))
        pi = pg.softmax_linear(theta, phi)
        assert_allclose(pi.sum(), 1.0)
        grads = np.array([pg.grad_log_softmax_linear(theta, phi, a) for a in range(A)])
        # E_pi[grad log pi] = 0 exactly (why a baseline adds no bias)
        assert_allclose(pi @ grads, np.zeros(d), atol=1e-12)
        eps = 1e-6
        for a in range(A):
            fd = [(np.log(pg.softmax_linear(theta + eps * e, phi)[a])
                   - np.log(pg.softmax_linear(theta - eps * e, phi)[a])) / (2 * eps)
                  for e in np.eye(d)]
            assert_allclose(grads[a], fd, atol=1e-7)
    # batched: (T, A, d) with (T,) actions
    phi = rng.normal(size=(6, 3, 2))
    acts = rng.integers(3, size=6)
    theta = rng.normal(size=2)
    assert_allclose(pg.grad_log_softmax_linear(theta, phi, acts),
                    [pg.grad_log_softmax_linear(theta, phi[t], acts[t]) for t in range(6)])
    with pytest.raises(ValueError):
        pg.grad_log_softmax_linear(theta, phi, acts[:3])
    with pytest.raises(ValueError):
        pg.softmax_linear(np.zeros(3), phi)


def test_eligibility_vector_batched_theta_is_row_by_row_the_single_theta_one():
    """theta (..., d) broadcasts against phi (..., A, d): one parameter vector per run gives
    each run exactly its own eligibility vector (chapter 9's per-step REINFORCE, many runs)."""
    rng = np.random.default_rng(7)
    R, A, d = 5, 3, 2
    theta = rng.normal(size=(R, d))
    acts = rng.integers(A, size=R)
    F = rng.normal(size=(A, d))                          # the same features for every run
    got = pg.grad_log_softmax_linear(theta, F, acts)
    assert got.shape == (R, d)
    np.testing.assert_array_equal(
        got, [pg.grad_log_softmax_linear(theta[r], F, acts[r]) for r in range(R)])
    phi = rng.normal(size=(R, A, d))                     # features of its own per run
    np.testing.assert_array_equal(
        pg.grad_log_softmax_linear(theta, phi, acts),
        [pg.grad_log_softmax_linear(theta[r], phi[r], acts[r]) for r in range(R)])
    # (T, R, d) parameters against (R, A, d) features: the batch shapes broadcast
    th3 = rng.normal(size=(4, R, d))
    a3 = rng.integers(A, size=(4, R))
    np.testing.assert_array_equal(
        pg.grad_log_softmax_linear(th3, phi, a3),
        [[pg.grad_log_softmax_linear(th3[t, r], phi[r], a3[t, r]) for r in range(R)]
         for t in range(4)])
    with pytest.raises(ValueError, match="does not broadcast"):
        pg.grad_log_softmax_linear(rng.normal(size=(4, d)), phi, acts)   # 4 runs vs 5
    with pytest.raises(ValueError, match="d = 3"):
        pg.grad_log_softmax_linear(rng.normal(size=(R, 3)), F, acts)     # d mismatch
    with pytest.raises(ValueError, match="action must have shape"):
        pg.grad_log_softmax_linear(theta, F, acts[:3])
    with pytest.raises(ValueError, match="vector"):
        pg.softmax_linear(theta, F)                      # softmax_linear stays single-theta


# -------------------------------------------------------------------------------------------
# REINFORCE on one episode
# -------------------------------------------------------------------------------------------
def test_returns_to_go_backwards_and_by_hand():
    assert_allclose(pg.returns_to_go([1.0, 0.0, 2.0], 0.9), [2.62, 1.8, 2.0])
    assert_allclose(pg.returns_to_go([1.0, 0.0, 2.0], 0.0), [1.0, 0.0, 2.0])
    assert_allclose(pg.returns_to_go([1.0, 1.0], 1.0, last_value=5.0), [7.0, 6.0])
    assert pg.returns_to_go([], 0.9).shape == (0,)
    rng = np.random.default_rng(2)
    r, g = rng.normal(size=12), 0.8
    assert_allclose(pg.returns_to_go(r, g),
                    [sum(g ** (j - t) * r[j] for j in range(t, 12)) for t in range(12)])
    with pytest.raises(ValueError):
        pg.returns_to_go(r, 1.5)


def test_reinforce_update_worked_example_and_gamma_t():
    phi = np.repeat(corridor.CORRIDOR_FEATURES[None], 1, axis=0)
    new = pg.reinforce_update(np.zeros(2), phi, [corridor.RIGHT], [-1.0], alpha=0.1, gamma=1.0)
    assert_allclose(new, [-0.05, 0.05])
    rng = np.random.default_rng(3)
    T, A, d, g = 7, 3, 4, 0.9
    theta, phi = rng.normal(size=d), rng.normal(size=(T, A, d))
    acts, rews = rng.integers(A, size=T), rng.normal(size=T)
    G = pg.returns_to_go(rews, g)
    elig = pg.grad_log_softmax_linear(theta, phi, acts)
    assert_allclose(pg.episode_gradient(theta, phi, acts, rews, gamma=g),
                    (g ** np.arange(T) * G) @ elig)
    assert_allclose(pg.episode_gradient(theta, phi, acts, rews, gamma=g, gamma_t=False,
                                        baseline=0.3), (G - 0.3) @ elig)
    assert_allclose(pg.reinforce_update(theta, phi, acts, rews, alpha=0.5, gamma=g),
                    theta + 0.5 * (g ** np.arange(T) * G) @ elig)


def test_torch_loss_gradient_is_minus_the_numpy_gradient_and_baseline_is_detached():
    rng = np.random.default_rng(4)
    T, A, d, g = 9, 3, 5, 0.95
    theta0, phi = rng.normal(size=d), rng.normal(size=(T, A, d))
    acts, rews = rng.integers(A, size=T), rng.normal(size=T)
    G = pg.returns_to_go(rews, g)
    theta = torch.tensor(theta0, requires_grad=True)
    b = torch.tensor(rng.normal(size=T), requires_grad=True)
    loss = pg.reinforce_loss(torch.tensor(phi) @ theta, torch.tensor(acts), torch.tensor(G),
                             baseline=b, gamma=g)
    loss.backward()
    expected = -pg.episode_gradient(theta0, phi, acts, rews, gamma=g,
                                    baseline=b.detach().numpy()) / T
    assert_allclose(theta.grad.numpy(), expected, atol=1e-12)
    assert b.grad is None                     # the baseline receives no gradient


def test_entropy_bonus_is_subtracted():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.5, 0.0]], requires_grad=True)
    acts, G = torch.tensor([0, 2]), torch.tensor([1.0, -1.0])
    base = pg.reinforce_loss(logits, acts, G)
    with_h = pg.reinforce_loss(logits, acts, G, beta=0.1)
    H = pg.entropy(logits)
    assert_allclose(with_h.item(), (base - 0.1 * H.mean()).item(), rtol=1e-6)
    p = torch.softmax(logits, -1)
    assert_allclose(H.detach().numpy(), (-(p * p.log()).sum(-1)).detach().numpy(), rtol=1e-6)
    assert_allclose(pg.entropy(torch.tensor([[1000.0, -1000.0]])).numpy(), [0.0], atol=1e-6)
    # a gradient step on -beta H alone raises the entropy
    only_h = pg.reinforce_loss(logits, acts, torch.zeros(2), beta=1.0)
    only_h.backward()
    with torch.no_grad():
        after = pg.entropy(logits - 0.1 * logits.grad)
    assert after.sum().item() > H.sum().item()


def test_value_loss_target_gets_no_gradient():
    v = torch.tensor([0.0, 1.0], requires_grad=True)
    G = torch.tensor([1.0, 3.0], requires_grad=True)
    loss = pg.value_loss(v, G)
    loss.backward()
    assert_allclose(loss.item(), (1 + 4) / 2)              # the mean squared error
    assert_allclose(v.grad.numpy(), [-1.0, -2.0])           # -2 (G - v) / T
    assert G.grad is None
    assert pg.value_loss is ac.value_loss                   # one critic loss, one scale


# -------------------------------------------------------------------------------------------
# the exact gradient and its Monte Carlo estimate
# -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("gamma", [0.0, 0.7, 1.0])
def test_exact_gradient_matches_finite_differences_of_J(gamma):
    rng = np.random.default_rng(5)
    for _ in range(4):
        mdp = random_mdp(4, 3, rng, gamma=gamma, n_terminal=1)
        phi, theta = _random_phi(rng, 4, 3, 3), rng.normal(size=3)
        eps = 1e-6
        fd = [(pg.expected_return(mdp, theta + eps * e, phi)
               - pg.expected_return(mdp, theta - eps * e, phi)) / (2 * eps) for e in np.eye(3)]
        assert_allclose(pg.exact_gradient(mdp, theta, phi), fd, atol=1e-6)
    # J is chapter 2's value
    pi = pg.policy_matrix(theta, phi)
    assert_allclose(pg.expected_return(mdp, theta, phi),
                    mdp.initial @ dp.policy_evaluation(mdp, pi))


def _mc_gradients(mdp, theta, phi, n, rng, baseline):
    env = rl101.envs.make_env(mdp)
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    out = []
    for k in range(n):
        if k:
            obs, _ = env.reset()
        feats, acts, rews = [], [], []
        done = False
        while not done:
            a = int(rng.choice(phi.shape[1], p=pg.softmax_linear(theta, phi[obs])))
            feats.append(phi[obs])
            acts.append(a)
            obs, r, term, trunc, _ = env.step(a)
            rews.append(r)
            done = term or trunc
        out.append(pg.episode_gradient(theta, np.array(feats), acts, rews, gamma=mdp.gamma,
                                       baseline=baseline))
    return np.array(out)


def _short_episodes_mdp(rng):
    """A random MDP whose episodes end with probability 0.3 each step (short episodes)."""
    m = random_mdp(4, 2, rng, gamma=0.9, n_terminal=1)
    P = m.dense_P()
    P[:3] = 0.7 * P[:3] / P[:3].sum(axis=2, keepdims=True)
    P[:3, :, 3] += 0.3
    P[:3] /= P[:3].sum(axis=2, keepdims=True)
    return MDP(P, m.dense_R(), 0.9, terminal=m.terminal)


def test_monte_carlo_gradient_is_unbiased_and_a_baseline_cuts_variance():
    rng = np.random.default_rng(6)
    mdp = _short_episodes_mdp(rng)
    phi, theta = _random_phi(rng, 4, 2, 2), rng.normal(size=2)
    exact = pg.exact_gradient(mdp, theta, phi)
    J = pg.expected_return(mdp, theta, phi)
    g0 = _mc_gradients(mdp, theta, phi, 1500, rng, 0.0)
    gb = _mc_gradients(mdp, theta, phi, 1500, rng, J)
    for g in (g0, gb):
        se = g.std(axis=0, ddof=1) / np.sqrt(len(g))
        assert np.all(np.abs(g.mean(axis=0) - exact) < 4 * se), (g.mean(0), exact, se)
    assert gb.var(axis=0).sum() < g0.var(axis=0).sum()


# -------------------------------------------------------------------------------------------
# the short corridor
# -------------------------------------------------------------------------------------------
def test_short_corridor_textbook_values():
    p_star = 2 - np.sqrt(2)
    assert_allclose(corridor.corridor_value(p_star), -(6 + 4 * np.sqrt(2)), rtol=1e-10)
    assert round(corridor.corridor_value(0.95)) == -44      # epsilon-greedy, mostly right
    assert round(corridor.corridor_value(0.05)) == -82      # epsilon-greedy, mostly left
    ps = np.linspace(0.01, 0.99, 99)
    v = np.array([corridor.corridor_value(p) for p in ps])
    assert_allclose(v, 2 * (ps - 2) / (ps * (1 - ps)), rtol=1e-9)
    assert abs(ps[np.argmax(v)] - p_star) < 0.01
    assert corridor.corridor_value(1.0) == -np.inf
    env = gym.make("rl101/ShortCorridor-v0")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert obs == 0
    for a, s2 in [(1, 1), (1, 0), (1, 1), (0, 2), (1, 3)]:     # right is left in state 1
        obs, r, term, _, _ = env.step(a)
        assert (obs, r) == (s2, -1.0)
    assert term
    # the corridor through the exact gradient: zero at p*, signs on either side
    phi = np.broadcast_to(corridor.CORRIDOR_FEATURES, (4, 2, 2))
    for p, sign in [(p_star, 0), (0.3, 1), (0.8, -1)]:
        theta = np.array([np.log(p / (1 - p)), 0.0])
        g = pg.exact_gradient(corridor.short_corridor(), theta, phi)
        if sign == 0:
            assert_allclose(g, 0.0, atol=1e-9)
        else:
            assert np.sign(g[0]) == sign


def test_reinforce_linear_on_the_corridor_reaches_p_star_over_seeds():
    env = gym.make("rl101/ShortCorridor-v0")
    F = corridor.CORRIDOR_FEATURES
    ps = []
    for seed in range(2):
        run = pg.reinforce_linear(env, F, n_episodes=400, rng=np.random.default_rng(seed),
                                  alpha=2**-9, baseline_alpha=2**-6)
        # P(right) averaged over the last 200 policies (the iterates are noisy)
        ps.append(pg.softmax(run.theta[200:] @ F.T)[:, 1].mean())
    assert all(abs(p - (2 - np.sqrt(2))) < 0.1 for p in ps), ps
    assert run.theta.shape == (401, 2) and run.returns.shape == (400,)
    assert_allclose(run.returns, -run.lengths)


def test_vectorised_runs_agree_with_single_runs_and_baseline_learns_faster():
    mdp = corridor.short_corridor()
    phi = np.broadcast_to(corridor.CORRIDOR_FEATURES, (4, 2, 2))
    theta0 = [0.0, np.log(4.0)]                  # p(right) = 0.2 at the start, v = -22.5
    kw = dict(n_runs=40, n_episodes=100, theta0=theta0)
    plain = pg.reinforce_linear_runs(mdp, phi, rng=np.random.default_rng(7), alpha=2**-12,
                                     **kw)
    base = pg.reinforce_linear_runs(mdp, phi, rng=np.random.default_rng(8), alpha=2**-9,
                                    baseline_alpha=2**-6, **kw)
    assert plain.returns.shape == (40, 100) and plain.theta.shape == (40, 101, 2)
    assert base.returns[:, -30:].mean() > plain.returns[:, -30:].mean()
    # the first episode's returns follow p = 0.2: mean -22.5
    first = np.concatenate([plain.returns[:, 0], base.returns[:, 0]])
    assert abs(first.mean() - corridor.corridor_value(0.2)) < 4 * first.std() / np.sqrt(80)
    env = gym.make("rl101/ShortCorridor-v0")
    p_one = [pg.softmax_linear(pg.reinforce_linear(
        env, corridor.CORRIDOR_FEATURES, n_episodes=100, rng=np.random.default_rng(s),
        alpha=2**-9, theta0=theta0, baseline_alpha=2**-6).theta[-1],
        corridor.CORRIDOR_FEATURES)[1] for s in range(5)]
    p_many = pg.softmax(base.theta[:, -1] @ corridor.CORRIDOR_FEATURES.T)[:, 1]
    # the same algorithm: mean P(right) after 100 episodes agrees within 4 standard errors
    se = np.sqrt(np.var(p_many, ddof=1) * (1 / 40 + 1 / 5))
    assert abs(np.mean(p_one) - p_many.mean()) < 4 * se + 0.01


# -------------------------------------------------------------------------------------------
# REINFORCE with networks
# -------------------------------------------------------------------------------------------
def test_reinforce_is_reproducible_and_records_history():
    def go(seed):
        return pg.reinforce(gym.make("CartPole-v1"), n_episodes=5,
                            rng=np.random.default_rng(seed), hidden=16)
    a, b, c = go(0), go(0), go(1)
    assert_allclose(a.history["return"], b.history["return"])
    assert not np.array_equal(a.history["return"], c.history["return"])
    assert_allclose(np.cumsum(a.history["length"]), a.history["step"])
    for p, q in zip(a.policy_net.parameters(), b.policy_net.parameters()):
        assert torch.equal(p, q)
    assert a.act(np.zeros(4, dtype=np.float32)) in (0, 1)
    assert_allclose(a.probs(np.zeros(4, dtype=np.float32)).sum(), 1.0)


def test_reinforce_budget_callback_and_bad_input():
    seen = []
    tr = pg.reinforce(gym.make("CartPole-v1"), n_episodes=50, rng=np.random.default_rng(0),
                      hidden=8, baseline=False, max_steps=300,
                      callback=lambda k, t: seen.append(k) or (StopIteration if k == 3
                                                               else None))
    assert tr.value_net is None and len(tr.history) <= 3 and seen[-1] == len(tr.history)
    with pytest.raises(TypeError):
        pg.reinforce(gym.make("CartPole-v1"), n_episodes=1, rng=0)
    with pytest.raises(ValueError):
        pg.reinforce(gym.make("CartPole-v1"), n_episodes=1, rng=np.random.default_rng(),
                     beta=-1.0)
    with pytest.raises(TypeError):
        pg.reinforce(gym.make("Pendulum-v1"), n_episodes=1, rng=np.random.default_rng())


def test_reinforce_learns_the_corridor_with_one_hot_states():
    # the network sees the state, so it can learn the deterministic optimum (3 steps)
    tr = pg.reinforce(gym.make("rl101/ShortCorridor-v0"), n_episodes=300,
                      rng=np.random.default_rng(0), hidden=16, lr=1e-2, gamma=1.0)
    assert tr.history["length"][-20:].mean() < 5


# -------------------------------------------------------------------------------------------
# gradient-free search
# -------------------------------------------------------------------------------------------
def test_nudge_search_and_cem_on_a_quadratic():
    target = np.array([1.0, -2.0, 0.5])

    def score(th):
        return -float(np.sum((th - target) ** 2))

    s = pg.nudge_search(score, np.zeros(3), step=0.5, n_iters=30)
    assert_allclose(s.theta, target, atol=0.05)
    assert np.all(np.diff(s.history) >= 0)          # it never accepts a worse point
    c = pg.cross_entropy_method(score, np.zeros(3), rng=np.random.default_rng(0),
                                sigma0=2.0, n_iters=15, population=30)
    assert_allclose(c.theta, target, atol=0.2)
    assert c.evaluations == 1 + 15 * 31


def test_linear_policy_return_on_cartpole():
    assert pg.linear_policy_return(np.zeros(5), seeds=(0, 1)) < 30     # always left
    assert pg.linear_policy_return([0.0, 0.0, 1.0, 1.0, 0.0], seeds=(0,)) > 150


def test_benchmark_module_smoke(capsys):
    from rl101.bench import pg as bench_pg

    r = bench_pg.run(0, 300, baseline=True, hidden=8)
    assert r["episodes"] is None and r["steps"] is None     # 300 steps cannot solve CartPole
    assert r["cpu"] > 0 and r["seconds"] > 0
    bench_pg.main(["--seeds", "1", "--budget", "200", "--no-baseline-seeds", "1"])
    out = capsys.readouterr().out
    assert "REINFORCE on CartPole-v1" in out and "baseline" in out and "0/1" in out
