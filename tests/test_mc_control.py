"""Tests for the learners of chapters 4-5 added in the second edition: constant-alpha MC and
Monte Carlo control (rl101.mc), Double Q-learning, exploration functions and regret
(rl101.control), and the windy gridworld / maximization-bias environments (rl101.envs).

Statistical checks use fixed seeds and tolerances far from the measured values.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from rl101 import envs
from rl101.control import (
    cumulative_regret,
    double_q_learning,
    double_q_update,
    evaluate_policy,
    exploration_function,
    q_learning,
    q_learning_explore,
    q_update_explore,
    sarsa,
)
from rl101.dp import policy_evaluation, policy_iteration, q_from_v, value_iteration
from rl101.mc import constant_alpha_mc, discounted_returns, mc_control, mc_control_update


class Recorder(gym.Wrapper):
    """Logs every (s, a, r) of the episodes it runs (to recompute returns by hand)."""

    def __init__(self, env):
        super().__init__(env)
        self.episodes: list[list[tuple[int, int, float]]] = []
        self._s = None

    def reset(self, **kwargs):
        s, info = self.env.reset(**kwargs)
        self.episodes.append([])
        self._s = int(s)
        return s, info

    def step(self, a):
        s2, r, term, trunc, info = self.env.step(a)
        self.episodes[-1].append((self._s, int(a), float(r)))
        self._s = int(s2)
        return s2, r, term, trunc, info


def rng(seed=0):
    return np.random.default_rng(seed)


# -- environments -------------------------------------------------------------------------
def test_windy_gridworld_matches_sutton_barto():
    m = envs.windy_gridworld()
    assert (m.nrow, m.ncol, m.n_actions, m.gamma) == (7, 10, 4, 1.0)
    start, goal = m.state(3, 0), m.state(3, 7)
    assert m.initial[start] == 1.0 and m.terminal[goal] and m.terminal.sum() == 1
    sol = value_iteration(m)
    np.testing.assert_allclose(sol.V[start], -15.0)  # the shortest path: 15 steps
    # East from (3, 3) (wind 1) lands in (2, 4); North from (0, 6) stays in row 0 (clipped)
    assert m.P[m.state(3, 3), envs.EAST, m.state(2, 4)] == 1.0
    assert m.P[m.state(0, 6), envs.NORTH, m.state(0, 6)] == 1.0
    # South from (3, 6) (wind 2): 3 + 1 - 2 = row 2
    assert m.P[m.state(3, 6), envs.SOUTH, m.state(2, 6)] == 1.0
    np.testing.assert_allclose(m.R[m.state(3, 6), envs.EAST, m.state(1, 7)], -1.0)


def test_windy_bad_input():
    with pytest.raises(ValueError, match="wind"):
        envs.windy_gridworld(wind=(0, -1, 2))
    with pytest.raises(ValueError, match="outside"):
        envs.windy_gridworld(goal=(9, 0))


def test_maximization_bias_mdp():
    m = envs.maximization_bias()
    assert m.shape == (5, 10)
    sol = value_iteration(m)
    Q = q_from_v(m, sol.V)
    np.testing.assert_allclose(Q[0], np.where(np.arange(10) % 2 == 0, -0.1, 0.0), atol=1e-9)
    np.testing.assert_allclose(Q[1], -0.1, atol=1e-9)
    # reward of B: mean -0.1, variance 1
    r = m.R[1, 0, [3, 4]]
    p = m.P[1, 0, [3, 4]]
    np.testing.assert_allclose([p @ r, p @ (r + 0.1) ** 2], [-0.1, 1.0])
    with pytest.raises(ValueError, match="n_b"):
        envs.maximization_bias(1)


def test_windy_sarsa_learns_like_sutton_barto():
    """Example 6.5: SARSA (alpha 0.5, epsilon 0.1) finishes 170 episodes in about 8000 steps,
    and its greedy policy then reaches the goal in close to 15 steps."""
    env = gym.make("rl101/WindyGridworld-v0")
    learned = sarsa(env, n_episodes=170, gamma=1.0, alpha=0.5, epsilon=0.1, rng=rng(0))
    steps = learned.history["length"].sum()
    assert 6000 < steps < 11000, steps
    h = evaluate_policy(env, learned.pi, n_episodes=1, rng=rng(1), max_steps=100)
    assert h["terminated"][0] and h["length"][0] <= 20


def test_windy_mc_control_stalls_on_non_terminating_policies():
    env = envs.make_env(envs.windy_gridworld())
    learned = mc_control(env, n_episodes=30, gamma=1.0, epsilon=0.1, rng=rng(0), max_steps=500)
    # most of its episodes are cut by the step limit: the greedy policy bumps into a border
    assert (~learned.history["terminated"]).mean() > 0.5


# -- constant-alpha MC ----------------------------------------------------------------------
def test_constant_alpha_mc_one_episode_by_hand():
    base = envs.make_env(envs.random_walk(5, controllable=True))
    env = Recorder(base)
    V = constant_alpha_mc(env, np.full((7, 2), 0.5), n_episodes=1, gamma=0.9, alpha=1.0,
                          rng=rng(3))
    (ep,) = env.episodes
    states = [s for s, _, _ in ep]
    G = discounted_returns([r for _, _, r in ep], 0.9)
    expected = np.zeros(7)
    for s, g in zip(states, G, strict=True):  # alpha = 1, every visit: the last visit wins
        expected[s] = g
    np.testing.assert_allclose(V, expected)
    env2 = Recorder(base)
    V1 = constant_alpha_mc(env2, np.full((7, 2), 0.5), n_episodes=1, gamma=0.9, alpha=1.0,
                           rng=rng(3), first_visit=True)
    expected1 = np.zeros(7)
    for s, g in reversed(list(zip(states, G, strict=True))):  # the first visit wins
        expected1[s] = g
    np.testing.assert_allclose(V1, expected1)


@pytest.mark.parametrize("first_visit", [True, False])
def test_constant_alpha_mc_converges_on_the_random_walk(first_visit):
    """The mean over 20 seeded runs of 200 episodes (alpha = 0.02) is near the true values
    (one run's error is about 0.1: constant-alpha MC is noisy)."""
    env = gym.make("rl101/RandomWalk5-v0")
    runs = np.random.SeedSequence(11).spawn(20)
    V = np.mean([constant_alpha_mc(env, np.ones((7, 1)), n_episodes=200, gamma=1.0,
                                   alpha=0.02, V0=0.5, first_visit=first_visit,
                                   rng=np.random.default_rng(r)) for r in runs], axis=0)
    np.testing.assert_allclose(V[1:6], envs.random_walk_values(5)[1:6], atol=0.06)


# -- MC control -----------------------------------------------------------------------------
@pytest.mark.parametrize("first_visit", [True, False])
def test_mc_control_sample_averages_by_hand(first_visit):
    base = envs.make_env(envs.random_walk(5, controllable=True))
    env = Recorder(base)
    learned = mc_control(env, n_episodes=3, gamma=0.9, epsilon=1.0, rng=rng(5),
                         first_visit=first_visit)
    total, count = np.zeros((7, 2)), np.zeros((7, 2))
    for ep in env.episodes:
        G = discounted_returns([r for _, _, r in ep], 0.9)
        seen = set()
        for (s, a, _), g in zip(ep, G, strict=True):
            if first_visit and (s, a) in seen:
                continue
            seen.add((s, a))
            total[s, a] += g
            count[s, a] += 1
    expected = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    np.testing.assert_allclose(learned.Q, expected)
    np.testing.assert_array_equal(learned.history["length"], [len(e) for e in env.episodes])


def test_mc_control_exploring_starts_finds_the_optimal_policy():
    m = envs.gridworld("book")
    sol = policy_iteration(m)
    env = envs.make_env(m)
    learned = mc_control(env, n_episodes=1000, gamma=0.9, epsilon=0.0, exploring_starts=True,
                         max_steps=100, rng=rng(0))
    np.testing.assert_allclose(policy_evaluation(m, learned.pi), sol.V, atol=0.07)


def test_mc_control_epsilon_soft_finds_the_optimal_policy():
    m = envs.gridworld("book")
    sol = policy_iteration(m)
    learned = mc_control(envs.make_env(m), n_episodes=1000, gamma=0.9, epsilon=0.1,
                         rng=rng(0))
    np.testing.assert_allclose(policy_evaluation(m, learned.pi), sol.V, atol=0.07)


def test_mc_control_is_seeded_and_checks_its_input():
    env = envs.make_env(envs.gridworld("book"))
    a = mc_control(env, n_episodes=20, gamma=0.9, rng=rng(2))
    b = mc_control(env, n_episodes=20, gamma=0.9, rng=rng(2))
    np.testing.assert_array_equal(a.Q, b.Q)
    with pytest.raises(TypeError, match="exploring_starts"):
        mc_control(gym.make("FrozenLake-v1"), n_episodes=2, gamma=0.9, rng=rng(),
                   exploring_starts=True)
    with pytest.raises(ValueError, match="gamma"):
        mc_control(env, n_episodes=2, gamma=1.5, rng=rng())
    with pytest.raises(TypeError, match="rng"):
        mc_control(env, n_episodes=2, gamma=0.9, rng=0)


# -- Double Q-learning ----------------------------------------------------------------------
def test_double_q_update_by_hand():
    Q1 = np.array([[0.0, 0.0], [1.0, 3.0]])
    Q2 = np.array([[0.0, 0.0], [5.0, 2.0]])
    n1, n2 = double_q_update(Q1, Q2, 0, 1, 1.0, 1, False, alpha=0.5, gamma=0.9,
                             update_first=True)
    # Q1 picks a' = 1 in state 1, Q2 values it: 2.0; target 1 + 0.9 * 2 = 2.8
    np.testing.assert_allclose(n1[0, 1], 1.4)
    np.testing.assert_array_equal(n2, Q2)
    m1, m2 = double_q_update(Q1, Q2, 0, 1, 1.0, 1, False, alpha=0.5, gamma=0.9,
                             update_first=False)
    # Q2 picks a' = 0, Q1 values it: 1.0; target 1.9
    np.testing.assert_allclose(m2[0, 1], 0.95)
    np.testing.assert_array_equal(m1, Q1)
    d1, _ = double_q_update(Q1, Q2, 0, 0, -2.0, 1, True, alpha=0.5, gamma=0.9,
                            update_first=True)
    np.testing.assert_allclose(d1[0, 0], -1.0)
    assert Q1[0, 1] == 0.0  # inputs unchanged
    with pytest.raises(ValueError, match="same shape"):
        double_q_update(Q1, Q2[:1], 0, 0, 0.0, 1, True, alpha=0.5, gamma=0.9,
                        update_first=True)


def _left_share(learner, n_runs, n_episodes):
    env = envs.make_env(envs.maximization_bias())
    runs = np.random.SeedSequence(7).spawn(n_runs)
    return np.array([learner(env, n_episodes=n_episodes, gamma=1.0, alpha=0.1, epsilon=0.1,
                             rng=np.random.default_rng(s)).history["length"] == 2
                     for s in runs]).mean(axis=0)


def test_double_q_reduces_maximization_bias():
    """Sutton & Barto's figure 6.5: over episodes 10-60, Q-learning goes left in most
    episodes, Double Q-learning far less often (100 seeded runs; measured 0.85 vs 0.45)."""
    ql = _left_share(q_learning, 100, 60)[10:].mean()
    dq = _left_share(double_q_learning, 100, 60)[10:].mean()
    assert ql > 0.7 and dq < 0.6 and ql - dq > 0.2, (ql, dq)


def test_double_q_converges_to_q_star():
    m = envs.maximization_bias(4, spread=0.0)  # deterministic rewards
    learned = double_q_learning(envs.make_env(m), n_episodes=600, gamma=1.0, alpha=0.2,
                                epsilon=0.5, rng=rng(4))
    Q = q_from_v(m, value_iteration(m).V)
    np.testing.assert_allclose(learned.Q[:2], Q[:2], atol=0.02)


# -- exploration functions and regret -------------------------------------------------------
def test_exploration_function_values():
    np.testing.assert_allclose(exploration_function([1.0, 2.0, 0.0], [0, 1, 3], k=2.0),
                               [3.0, 3.0, 0.5])
    with pytest.raises(ValueError, match="k"):
        exploration_function(0.0, 1, k=-1.0)
    with pytest.raises(ValueError, match="counts"):
        exploration_function(0.0, -1, k=1.0)


def test_q_update_explore_by_hand():
    Q = np.array([[0.0, 0.0], [1.0, 0.5]])
    N = np.array([[0, 0], [4, 0]])
    # f in state 1: 1 + 2/5 = 1.4 and 0.5 + 2/1 = 2.5 -> max 2.5; target 0 + 0.5 * 2.5
    new = q_update_explore(Q, N, 0, 1, 0.0, 1, False, alpha=1.0, gamma=0.5, k=2.0)
    np.testing.assert_allclose(new[0, 1], 1.25)
    np.testing.assert_allclose(q_update_explore(Q, N, 0, 1, 3.0, 1, True, alpha=0.5,
                                                gamma=0.5, k=2.0)[0, 1], 1.5)
    assert Q[0, 1] == 0.0


def test_q_learning_explore_with_k_0_is_greedy_q_learning():
    env = gym.make("rl101/CliffWalking-v0")
    a = q_learning_explore(env, n_episodes=30, gamma=1.0, alpha=0.5, k=0.0, rng=rng(3))
    b = q_learning(env, n_episodes=30, gamma=1.0, alpha=0.5, epsilon=0.0, rng=rng(3))
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.history, b.history)


def test_q_learning_explore_finds_the_cliff_path_without_random_actions():
    env = gym.make("rl101/CliffWalking-v0")
    learned = q_learning_explore(env, n_episodes=200, gamma=1.0, alpha=0.5, k=2.0,
                                 rng=rng(1))
    np.testing.assert_allclose(learned.history["return"][-10:], -13.0)


def test_cumulative_regret():
    h = np.zeros(3, dtype=envs.tabular.np.dtype([("return", float), ("length", int),
                                                 ("terminated", bool)]))
    h["return"] = [-20.0, -15.0, -13.0]
    np.testing.assert_allclose(cumulative_regret(h, -13.0), [7.0, 9.0, 9.0])
    np.testing.assert_allclose(cumulative_regret([1.0, 0.0], 1.0), [0.0, 1.0])


# -- the pure MC control update -------------------------------------------------------------
def test_mc_control_update_by_hand():
    Q, N = np.zeros((3, 2)), np.zeros((3, 2))
    episode = [(0, 1, 1.0), (1, 0, 0.0), (0, 1, 2.0)]  # (0, 1) visited twice
    q1, n1 = mc_control_update(Q, N, episode, gamma=0.5)
    # returns: zeta_2 = 2, zeta_1 = 0 + 0.5 * 2 = 1, zeta_0 = 1 + 0.5 * 1 = 1.5
    np.testing.assert_allclose(q1, [[0, 1.5], [1.0, 0], [0, 0]])
    np.testing.assert_allclose(n1, [[0, 1], [1, 0], [0, 0]])
    q2, n2 = mc_control_update(Q, N, episode, gamma=0.5, first_visit=False)
    np.testing.assert_allclose(q2, [[0, 1.75], [1.0, 0], [0, 0]])  # mean of 1.5 and 2
    np.testing.assert_allclose(n2, [[0, 2], [1, 0], [0, 0]])
    q3, _ = mc_control_update(q1, n1, [(0, 1, 0.5)], gamma=0.5)
    np.testing.assert_allclose(q3[0, 1], 1.0)  # running mean of 1.5 and 0.5
    q4, _ = mc_control_update(Q, N, episode, gamma=0.5, alpha=0.1)
    np.testing.assert_allclose(q4[0, 1], 0.15)
    assert Q.sum() == 0 and N.sum() == 0
    with pytest.raises(ValueError, match="same shape"):
        mc_control_update(Q, N[:2], episode, gamma=0.5)


def test_mc_control_update_matches_mc_control():
    base = envs.make_env(envs.random_walk(5, controllable=True))
    env = Recorder(base)
    learned = mc_control(env, n_episodes=5, gamma=0.9, epsilon=1.0, rng=rng(8))
    Q, N = np.zeros((7, 2)), np.zeros((7, 2))
    for ep in env.episodes:
        Q, N = mc_control_update(Q, N, ep, gamma=0.9)
    np.testing.assert_allclose(learned.Q, Q)
