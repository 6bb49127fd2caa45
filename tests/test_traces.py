"""Tests of rl101.traces: eligibility traces, TD(lambda), SARSA(lambda), Watkins's
Q(lambda)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from rl101 import envs
from rl101.control import q_learning, sarsa
from rl101.dp import q_from_v, value_iteration
from rl101.td import td0
from rl101.traces import q_lambda, sarsa_lambda, td_lambda, trace_update

WALK_POLICY = np.ones((7, 1))


def seeds(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def small_grid():
    return envs.gridworld(["...G", ".#..", "...."], noise=0.0, gamma=0.9)


# -- the trace step ----------------------------------------------------------------------------
def test_trace_update_accumulating_and_replacing():
    e = np.zeros((3, 2))
    e1 = trace_update(e, 0, 1, gamma=0.9, lam=0.5, kind="accumulating")
    assert_allclose(e1, [[0, 1], [0, 0], [0, 0]])
    e2 = trace_update(e1, 0, 1, gamma=0.9, lam=0.5, kind="accumulating")
    assert_allclose(e2, [[0, 1.45], [0, 0], [0, 0]])  # 0.45 * 1 + 1
    e3 = trace_update(e2, 2, 0, gamma=0.9, lam=0.5, kind="replacing")
    assert_allclose(e3, [[0, 0.6525], [0, 0], [1, 0]])
    e4 = trace_update(e3, 0, 1, gamma=0.9, lam=0.5, kind="replacing")
    assert_allclose(e4, [[0, 1.0], [0, 0], [0.45, 0]])
    assert_allclose(e, 0.0)  # pure
    # state traces
    v = trace_update(np.array([1.0, 0.0]), 1, gamma=1.0, lam=0.5)
    assert_allclose(v, [0.5, 1.0])
    # lam = 0 keeps only the current pair: one-step TD
    assert_allclose(trace_update(e2, 1, 0, gamma=0.9, lam=0.0), [[0, 0], [1, 0], [0, 0]])


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((np.zeros((2, 2)), 0, 0), {"lam": 1.5}, r"lam must lie in \[0, 1\]"),
        ((np.zeros((2, 2)), 0, 0), {"lam": -0.1}, r"lam must lie in \[0, 1\]"),
        ((np.zeros((2, 2)), 0, 0), {"gamma": 2.0}, r"gamma must lie in \[0, 1\]"),
        ((np.zeros((2, 2)), 0, 0), {"kind": "dutch"}, "kind must be one of"),
        ((np.zeros((2, 2)), 0), {}, r"shape \(S,\)"),
        ((np.zeros(2), 0, 1), {}, r"shape \(S, A\)"),
        ((np.zeros((2, 2)), 0, 2), {}, "a must be an integer"),
    ],
)
def test_trace_update_bad_input(args, kwargs, match):
    kw = {"gamma": 0.9, "lam": 0.5, **kwargs}
    with pytest.raises(ValueError, match=match):
        trace_update(*args, **kw)


# -- TD(lambda) ----------------------------------------------------------------------------------
def test_td_lambda_zero_is_td0():
    env = envs.make_env(envs.random_walk(5))
    for traces in ("accumulating", "replacing"):
        a = td_lambda(env, WALK_POLICY, n_episodes=50, gamma=1.0, lam=0.0, alpha=0.1,
                      rng=np.random.default_rng(3), traces=traces)
        b = td0(env, WALK_POLICY, n_episodes=50, gamma=1.0, alpha=0.1,
                rng=np.random.default_rng(3))
        assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("traces", ["accumulating", "replacing"])
def test_td_lambda_converges_on_the_random_walk(traces):
    """Sutton & Barto example 6.2's walk, V(i) = i / 6: lam = 0.8, alpha = 0.05, 20 runs of
    300 episodes. The run-to-run spread (constant step size) is about 0.08, so the mean's
    standard error is below 0.03; the tolerance, 0.075, is about 4 of them."""
    env = envs.make_env(envs.random_walk(5))
    runs = np.array([td_lambda(env, WALK_POLICY, n_episodes=300, gamma=1.0, lam=0.8,
                               alpha=0.05, traces=traces, rng=rng) for rng in seeds(1, 20)])
    truth = envs.random_walk_values(5)
    se = runs.std(axis=0, ddof=1) / np.sqrt(len(runs))
    assert se.max() < 0.03
    assert_allclose(runs.mean(axis=0), truth, atol=0.075)


def test_td_lambda_one_is_monte_carlo_like():
    """lam = 1 on the 5-state walk: each episode moves every visited state towards its
    return (0 or 1), so after one episode all visited states moved the same way."""
    env = envs.make_env(envs.random_walk(5))
    V = td_lambda(env, WALK_POLICY, n_episodes=1, gamma=1.0, lam=1.0, alpha=0.1,
                  traces="replacing", rng=np.random.default_rng(0), V0=0.5)
    moved = V[1:6][V[1:6] != 0.5]
    assert len(moved) >= 1
    assert np.all(moved > 0.5) or np.all(moved < 0.5)


# -- control ---------------------------------------------------------------------------------
def test_sarsa_lambda_zero_is_sarsa():
    env = envs.make_env(small_grid())
    a = sarsa_lambda(env, n_episodes=80, gamma=0.9, lam=0.0, alpha=0.5, epsilon=0.2,
                     rng=np.random.default_rng(4))
    b = sarsa(env, n_episodes=80, gamma=0.9, alpha=0.5, epsilon=0.2,
              rng=np.random.default_rng(4))
    assert_array_equal(a.history, b.history)
    assert_allclose(a.Q, b.Q, atol=1e-12)


def test_q_lambda_converges_to_q_star_and_cuts_its_traces():
    """Watkins's Q(lambda) is off-policy: with uniformly random behaviour (epsilon = 1) and
    lam = 1 it still learns Q* exactly on a deterministic grid, because the traces are cut
    after every exploratory (non-greedy) action. SARSA(lambda) with the same behaviour
    learns the random policy's values instead, far below Q*."""
    mdp = small_grid()
    Q_star = q_from_v(mdp, value_iteration(mdp, tol=1e-12).V)
    env = envs.make_env(mdp)
    for rng in seeds(5, 2):
        learned = q_lambda(env, n_episodes=150, gamma=0.9, lam=1.0, alpha=0.5, epsilon=1.0,
                           rng=rng)
        assert_allclose(learned.Q, Q_star, atol=1e-9)
    on_policy = sarsa_lambda(env, n_episodes=150, gamma=0.9, lam=1.0, alpha=0.5, epsilon=1.0,
                             rng=np.random.default_rng(0))
    assert np.abs(on_policy.Q - Q_star).max() > 0.3
    # with epsilon-greedy behaviour and replacing traces too
    learned = q_lambda(env, n_episodes=600, gamma=0.9, lam=0.9, alpha=0.5, epsilon=0.5,
                       traces="replacing", rng=np.random.default_rng(1))
    assert_allclose(learned.Q, Q_star, atol=1e-3)


def test_q_lambda_escapes_the_maze_faster_than_q_learning():
    """The SCOOL deck: "100 runs of Q-Learning vs. 100 runs of Q(lambda = 0.9)" in the maze.
    Here 10 seeded runs each on the fully observed maze (r = 100 at the goal, gamma 0.9,
    alpha 0.1, epsilon 0.1, start anywhere), 60 episodes: the traces spread the first
    reward along the path, so Q(0.9) needs far fewer steps (we measured it faster in 10 of
    10 paired runs, with about half the steps)."""
    env = envs.maze_schedule("original", 1, observation="position")(0)
    kw = {"n_episodes": 60, "gamma": 0.9, "alpha": 0.1, "epsilon": 0.1}
    q_steps = np.array([q_learning(env, rng=rng, **kw).history["length"].sum()
                        for rng in seeds(2, 10)])
    lam_steps = np.array([q_lambda(env, lam=0.9, rng=rng, **kw).history["length"].sum()
                          for rng in seeds(2, 10)])
    assert (lam_steps < q_steps).sum() >= 8
    assert lam_steps.mean() < 0.7 * q_steps.mean()


def test_q_lambda_in_the_perceptual_maze():
    """The deck's own agent sees only its 4 neighbouring cells: Q(0.9) still learns to escape
    (the traces help through the aliasing); the last episodes are short."""
    env = gym.make("rl101/PerceptualMaze-v0")
    runs = [q_lambda(env, n_episodes=60, gamma=0.9, lam=0.9, alpha=0.1, epsilon=0.1, rng=rng)
            for rng in seeds(3, 4)]
    first = np.mean([r.history["length"][:10].mean() for r in runs])
    last = np.mean([r.history["length"][-20:].mean() for r in runs])
    assert last < first / 3
    assert all(r.history["terminated"][-20:].all() for r in runs)
    assert runs[0].Q.shape == (16, 4)


def test_reproducible_and_histories():
    env = envs.make_env(small_grid())
    for learner in (q_lambda, sarsa_lambda):
        a = learner(env, n_episodes=20, gamma=0.9, lam=0.8, alpha=0.3,
                    rng=np.random.default_rng(9))
        b = learner(env, n_episodes=20, gamma=0.9, lam=0.8, alpha=0.3,
                    rng=np.random.default_rng(9))
        assert_array_equal(a.history, b.history)
        assert_array_equal(a.Q, b.Q)
        assert a.history["terminated"].all() and a.history.shape == (20,)
    a = td_lambda(envs.make_env(envs.random_walk(5)), WALK_POLICY, n_episodes=10, gamma=1.0,
                  lam=0.5, alpha=0.1, rng=np.random.default_rng(9))
    b = td_lambda(envs.make_env(envs.random_walk(5)), WALK_POLICY, n_episodes=10, gamma=1.0,
                  lam=0.5, alpha=0.1, rng=np.random.default_rng(9))
    assert_array_equal(a, b)


def test_maze_schedule_with_q_lambda():
    """The wall blocking the learned path at episode 180, shortened: switch at 40."""
    schedule = envs.maze_schedule("wall_blocks", 40, observation="position")
    learned = q_lambda(schedule, n_episodes=100, gamma=0.9, lam=0.9, alpha=0.2, epsilon=0.1,
                       rng=np.random.default_rng(0))
    assert learned.history["terminated"][-20:].all()


# -- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize("learner", [q_lambda, sarsa_lambda])
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lam": 1.5}, r"lam must lie in \[0, 1\]"),
        ({"lam": -0.5}, r"lam must lie in \[0, 1\]"),
        ({"gamma": 1.2}, r"gamma must lie in \[0, 1\]"),
        ({"alpha": -1.0}, r"alpha must lie in \[0, 1\]"),
        ({"epsilon": -0.1}, r"epsilon must lie in \[0, 1\]"),
        ({"traces": "dutch"}, "traces must be one of"),
    ],
)
def test_lambda_control_bad_input(learner, kwargs, match):
    args = {"n_episodes": 2, "gamma": 0.9, "lam": 0.5, "alpha": 0.1,
            "rng": np.random.default_rng(0)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        learner(envs.make_env(small_grid()), **args)


def test_lambda_learners_reject_non_discrete_spaces():
    for learner in (q_lambda, sarsa_lambda):
        with pytest.raises(TypeError, match="Discrete observation and action spaces"):
            learner(gym.make("CartPole-v1"), n_episodes=1, gamma=0.9, lam=0.5, alpha=0.1,
                    rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="Discrete"):
        td_lambda(gym.make("CartPole-v1"), lambda s, rng: 0, n_episodes=1, gamma=0.9,
                  lam=0.5, alpha=0.1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"lam must lie in \[0, 1\]"):
        td_lambda(envs.make_env(envs.random_walk(5)), WALK_POLICY, n_episodes=1, gamma=1.0,
                  lam=2.0, alpha=0.1, rng=np.random.default_rng(0))
