"""Tests of rl101.control (Q-learning, SARSA, expected SARSA, action selection) and
rl101.schedules."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

from rl101 import envs
from rl101.control import (
    HISTORY_DTYPE,
    Learned,
    epsilon_greedy,
    evaluate_policy,
    expected_sarsa,
    expected_sarsa_update,
    greedy_action,
    q_learning,
    q_update,
    sarsa,
    sarsa_update,
    softmax_action,
    softmax_probabilities,
)
from rl101.dp import q_from_v, value_iteration
from rl101.envs import EAST, NORTH
from rl101.mdp import MDP
from rl101.schedules import (
    Constant,
    Schedule,
    as_schedule,
    constant,
    exponential_decay,
    inverse_count,
    linear_decay,
)

LEARNERS = [q_learning, sarsa, expected_sarsa]


def seeds(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def small_grid() -> MDP:
    """A deterministic 3x4 grid, goal +1, gamma 0.9, start anywhere."""
    return envs.gridworld(["...G", ".#..", "...."], noise=0.0, gamma=0.9)


class ActionRecorder(gym.Wrapper):
    """Counts the actions an agent sends to the environment."""

    def __init__(self, env):
        super().__init__(env)
        self.counts = np.zeros(env.action_space.n, dtype=int)

    def step(self, action):
        self.counts[action] += 1
        return self.env.step(action)


def one_step_env(n_actions: int = 4) -> gym.Env:
    """One state; every action ends the episode with reward 0."""
    P = np.zeros((2, n_actions, 2))
    P[0, :, 1] = 1.0
    P[1, :, 1] = 1.0
    return envs.make_env(MDP(P, np.zeros_like(P), 1.0, terminal=[False, True],
                             initial=[1.0, 0.0]))


# -- single updates: the topic notes' worked example ---------------------------------------
def test_q_update_worked_example():
    """Q((5,5), North) = 8.250 -> 8.325: r = -1, max Q((5,6), .) = 10, alpha 0.1, gamma 1."""
    mdp = envs.gridworld("worked")
    s, s2 = mdp.state_xy(5, 5), mdp.state_xy(5, 6)
    Q = np.zeros(mdp.shape)
    Q[s] = [8.250, 7.008, 6.704, 5.840]  # North East South West, as in the deck's table
    Q[s2] = [2.318, 10.000, 7.511, 7.370]
    assert mdp.P[s, NORTH, s2] == 1.0 and mdp.R[s, NORTH, s2] == -1.0
    Q1 = q_update(Q, s, NORTH, -1.0, s2, False, alpha=0.1, gamma=1.0)
    assert_allclose(Q1[s, NORTH], 8.325, atol=1e-12)
    assert_allclose(np.delete(Q1.ravel(), s * 4 + NORTH), np.delete(Q.ravel(), s * 4 + NORTH))
    assert Q[s, NORTH] == 8.250  # pure: a new table
    # the last step into the goal (+10) does not bootstrap
    goal_side = mdp.state_xy(5, 6)
    assert_allclose(q_update(Q, goal_side, EAST, 10.0, 0, True, alpha=0.1, gamma=1.0)
                    [goal_side, EAST], 10.0)


def test_sarsa_and_expected_sarsa_updates():
    Q = np.array([[1.0, 2.0], [4.0, 0.0]])
    # SARSA bootstraps from the action taken next, not the max
    assert_allclose(sarsa_update(Q, 0, 0, 1.0, 1, 1, False, alpha=0.5, gamma=0.5)[0, 0],
                    1.0 + 0.5 * (1.0 + 0.5 * 0.0 - 1.0))
    # expected SARSA, epsilon = 0.5 over 2 actions: pi(s') = (0.75, 0.25)
    expected = 1.0 + 0.5 * 0.75 * 4.0
    assert_allclose(expected_sarsa_update(Q, 0, 0, 1.0, 1, False, alpha=1.0, gamma=0.5,
                                          epsilon=0.5)[0, 0], expected)
    # epsilon = 0 is Q-learning, epsilon = 1 the uniform mean
    assert_allclose(expected_sarsa_update(Q, 0, 1, 0.0, 1, False, alpha=1.0, gamma=1.0,
                                          epsilon=0.0), q_update(Q, 0, 1, 0.0, 1, False,
                                                                 alpha=1.0, gamma=1.0))
    assert_allclose(expected_sarsa_update(Q, 0, 1, 0.0, 1, False, alpha=1.0, gamma=1.0,
                                          epsilon=1.0)[0, 1], 2.0)
    with pytest.raises(ValueError, match="alpha"):
        q_update(Q, 0, 0, 0.0, 1, False, alpha=-0.1, gamma=1.0)
    with pytest.raises(ValueError, match="gamma"):
        sarsa_update(Q, 0, 0, 0.0, 1, 0, False, alpha=0.1, gamma=2.0)
    with pytest.raises(ValueError, match="a must be an integer"):
        q_update(Q, 0, 5, 0.0, 1, False, alpha=0.1, gamma=1.0)


# -- action selection ----------------------------------------------------------------------
def test_epsilon_greedy_rate():
    """P(greedy) = 1 - eps + eps / A = 0.85 for eps = 0.2, A = 4; binomial 4-sigma check."""
    rng = np.random.default_rng(0)
    n = 20_000
    actions = np.array([epsilon_greedy([0.0, 1.0, 0.0, 0.0], 0.2, rng) for _ in range(n)])
    counts = np.bincount(actions, minlength=4)
    p = np.array([0.05, 0.85, 0.05, 0.05])
    assert np.all(np.abs(counts - n * p) <= 4 * np.sqrt(n * p * (1 - p))), counts
    # greedy ties are broken uniformly at random
    ties = np.bincount([greedy_action([2.0, 2.0, 0.0, 2.0], rng) for _ in range(6000)],
                       minlength=4)
    assert ties[2] == 0
    assert stats.chisquare(ties[[0, 1, 3]]).pvalue > 1e-4


def test_softmax():
    assert_allclose(softmax_probabilities([0.0, np.log(3.0)], 1.0), [0.25, 0.75])
    assert_allclose(softmax_probabilities([1e6, 0.0], 1.0), [1.0, 0.0])  # stable
    assert_allclose(softmax_probabilities([5.0, 1.0, 3.0], 1e6), 1 / 3, atol=1e-5)  # hot
    rng = np.random.default_rng(1)
    row = [1.0, 0.0, 2.0]
    n = 12_000
    counts = np.bincount([softmax_action(row, 0.5, rng) for _ in range(n)], minlength=3)
    p = softmax_probabilities(row, 0.5)
    assert stats.chisquare(counts, n * p).pvalue > 1e-4
    with pytest.raises(ValueError, match="temperature"):
        softmax_probabilities(row, 0.0)


def test_learner_exploration_rate_and_ties():
    """Inside the learners: epsilon-greedy with eps = 0.3 on a fixed Q (alpha = 0) picks the
    greedy action with probability 0.7 + 0.3 / 4; an all-zero Q is a uniform random walk
    (ties at random, not "always North"); softmax matches its probabilities."""
    n = 8000
    env = ActionRecorder(one_step_env())
    q_learning(env, n_episodes=n, gamma=1.0, alpha=0.0, epsilon=0.3,
               Q0=np.array([[0.0, 0.0, 1.0, 0.0], [0, 0, 0, 0]]), rng=np.random.default_rng(2))
    p = np.array([0.075, 0.075, 0.775, 0.075])
    assert np.all(np.abs(env.counts - n * p) <= 4 * np.sqrt(n * p * (1 - p))), env.counts

    env = ActionRecorder(one_step_env())
    sarsa(env, n_episodes=n, gamma=1.0, alpha=0.0, epsilon=0.0, rng=np.random.default_rng(3))
    assert stats.chisquare(env.counts).pvalue > 1e-4

    env = ActionRecorder(one_step_env(3))
    Q0 = np.array([[1.0, 0.0, 2.0], [0, 0, 0]])
    expected_sarsa(env, n_episodes=n, gamma=1.0, alpha=0.0, exploration="softmax",
                   temperature=0.5, Q0=Q0, rng=np.random.default_rng(4))
    assert stats.chisquare(env.counts, n * softmax_probabilities(Q0[0], 0.5)).pvalue > 1e-4


# -- convergence -----------------------------------------------------------------------------
def test_q_learning_converges_to_q_star():
    """Deterministic grid, uniformly random behaviour (epsilon = 1: Q-learning is
    off-policy), alpha = 0.5: asynchronous value iteration, exact to round-off."""
    mdp = small_grid()
    Q_star = q_from_v(mdp, value_iteration(mdp, tol=1e-12).V)
    env = envs.make_env(mdp)
    for rng in seeds(10, 3):
        learned = q_learning(env, n_episodes=200, gamma=0.9, alpha=0.5, epsilon=1.0, rng=rng)
        assert_allclose(learned.Q, Q_star, atol=1e-9)
        assert_array_equal(learned.pi[~mdp.terminal],
                           value_iteration(mdp).pi[~mdp.terminal])


@pytest.mark.parametrize("learner", [sarsa, expected_sarsa])
def test_sarsa_converges_to_q_star_with_decaying_epsilon(learner):
    """SARSA learns the value of its exploring policy; with epsilon -> 0 (linear decay to 0
    over 800 of 1000 episodes) its greedy values reach V* = max_a Q* and its greedy policy
    is optimal. The other actions keep values from the exploring phase, which lie below Q*
    (rewards are non-negative and Q starts at 0): never optimistic."""
    mdp = small_grid()
    V_star = value_iteration(mdp, tol=1e-12).V
    Q_star = q_from_v(mdp, V_star)
    env = envs.make_env(mdp)
    live = ~mdp.terminal
    for rng in seeds(11, 3):
        learned = learner(env, n_episodes=1000, gamma=0.9, alpha=0.5,
                          epsilon=linear_decay(1.0, 0.0, n=800), rng=rng)
        assert_allclose(learned.V, V_star, atol=0.02)
        assert_allclose(Q_star[np.flatnonzero(live), learned.pi[live]], V_star[live],
                        atol=1e-12)
        assert np.all(learned.Q <= Q_star + 0.02)


def test_sarsa_beats_q_learning_online_on_the_cliff():
    """Sutton & Barto example 6.6 and its figure: alpha 0.5, epsilon 0.1, 500 episodes. SARSA
    learns the safe path and earns about -25 per episode online; Q-learning learns the
    optimal path along the edge, falls now and then, and earns about -50. Mean of the last
    100 episodes over 10 seeded runs (we measured -25.0 and -49.4, run-to-run spreads 3.6
    and 5.7: standard errors 1.1 and 1.8)."""
    env = envs.make_env(envs.gridworld("cliff"))
    kw = {"n_episodes": 500, "gamma": 1.0, "alpha": 0.5, "epsilon": 0.1}
    sarsa_runs = [sarsa(env, rng=rng, **kw).history["return"][-100:].mean()
                  for rng in seeds(20, 10)]
    q_runs = [q_learning(env, rng=rng, **kw).history["return"][-100:].mean()
              for rng in seeds(21, 10)]
    assert np.mean(sarsa_runs) > np.mean(q_runs) + 15
    # the figure's levels, read off the textbook's plot: allow ~4 standard errors
    assert_allclose(np.mean(sarsa_runs), -25, atol=5)
    assert_allclose(np.mean(q_runs), -50, atol=8)


# -- history, reproducibility, callbacks, environments that change ----------------------------
def test_history_and_reproducibility():
    env = envs.make_env(small_grid())
    runs = [q_learning(env, n_episodes=50, gamma=0.9, alpha=0.3, epsilon=0.2,
                       rng=np.random.default_rng(seed)) for seed in (5, 5, 6)]
    a, b, c = runs
    assert isinstance(a, Learned)
    assert a.history.dtype == HISTORY_DTYPE and a.history.shape == (50,)
    assert_array_equal(a.history, b.history)
    assert_array_equal(a.Q, b.Q)
    assert not np.array_equal(a.history, c.history)
    # every episode of this grid ends in the goal, with reward 1, no discount in the return
    assert a.history["terminated"].all()
    assert_allclose(a.history["return"], 1.0)
    assert (a.history["length"] >= 1).all()
    for learner in LEARNERS:
        x = learner(env, n_episodes=20, gamma=0.9, alpha=0.3, rng=np.random.default_rng(1))
        y = learner(env, n_episodes=20, gamma=0.9, alpha=0.3, rng=np.random.default_rng(1))
        assert_array_equal(x.history, y.history)
        assert_array_equal(x.Q, y.Q)


def test_max_steps_truncates_and_callback_sees_copies():
    env = envs.make_env(envs.gridworld("cliff"))
    snapshots = []
    learned = q_learning(env, n_episodes=5, gamma=1.0, alpha=0.5, epsilon=0.1, max_steps=7,
                         rng=np.random.default_rng(0),
                         callback=lambda ep, Q: snapshots.append((ep, Q)))
    assert (learned.history["length"] <= 7).all()
    assert not learned.history["terminated"].any()
    assert [ep for ep, _ in snapshots] == [0, 1, 2, 3, 4]
    assert_array_equal(snapshots[-1][1], learned.Q)
    snapshots[-1][1][:] = 1e9
    assert learned.Q.max() < 1e9


def test_env_factory_switches_environments():
    """env may be a callable episode -> env: the deck's maze whose goal moves at episode 60
    (here the fully observed maze, goal moved far away at episode 40)."""
    schedule = envs.maze_schedule("goal_farther", 40, observation="position")
    asked = []

    def factory(ep):
        asked.append(ep)
        return schedule(ep)

    learned = q_learning(factory, n_episodes=120, gamma=0.9, alpha=0.5, epsilon=0.1,
                         rng=np.random.default_rng(0))
    assert asked[1:] == list(range(120))  # (the first call reads the spaces)
    new_goal = envs.maze_mdp("goal_farther")
    after = evaluate_policy(schedule(100), learned.pi, n_episodes=100,
                            rng=np.random.default_rng(1))
    assert after["terminated"].mean() > 0.9  # the greedy policy now finds the new goal
    assert new_goal.exits[new_goal.state(5, 0)]


def test_schedules_drive_the_learners():
    """alpha and epsilon as schedules per episode, per step and per visit."""
    env = envs.make_env(small_grid())
    seen = []

    def eps(ep):
        seen.append(ep)
        return 0.5

    q_learning(env, n_episodes=10, gamma=0.9, alpha=inverse_count(), epsilon=eps,
               rng=np.random.default_rng(0))
    assert seen == list(range(10))
    # alpha = 1 / (1 + n(s, a)) on a deterministic chain: the first update takes alpha = 1
    chain = envs.make_env(envs.gridworld(["S.G"], noise=0.0, gamma=1.0))
    Q0 = np.array([[0, 1.0, 0, 0], [0, 5.0, 0, 0], [0] * 4])  # East greedy in 0 and 1
    learned = q_learning(chain, n_episodes=1, gamma=1.0, alpha=inverse_count(), epsilon=0.0,
                         Q0=Q0, rng=np.random.default_rng(0), max_steps=1)
    assert_allclose(learned.Q[0, EAST], 5.0)  # 1 + 1 * (0 + 5 - 1): the target, copied
    # two greedy episodes 0 -> 1 -> G (+1): episode 1 sets Q(0, E) = 5, Q(1, E) = 1 (alpha 1);
    # episode 2 takes alpha = 1/2 for both: Q(0, E) = 5 + (1 - 5) / 2 = 3, Q(1, E) = 1
    learned = q_learning(chain, n_episodes=2, gamma=1.0, alpha=inverse_count(), epsilon=0.0,
                         Q0=Q0, rng=np.random.default_rng(0))
    assert_allclose(learned.Q[[0, 1], EAST], [3.0, 1.0])
    # an epsilon decaying per step reaches 0 and the walk turns greedy
    for learner in LEARNERS:
        learned = learner(env, n_episodes=30, gamma=0.9, alpha=0.5,
                          epsilon=exponential_decay(1.0, 0.0, 0.05, per="step"),
                          rng=np.random.default_rng(1))
        assert learned.history.shape == (30,)
        learner(env, n_episodes=5, gamma=0.9, alpha=0.5, epsilon=inverse_count(0.5),
                rng=np.random.default_rng(1))
        learner(env, n_episodes=5, gamma=0.9, alpha=0.5, exploration="softmax",
                temperature=exponential_decay(5.0, 0.1, 0.1), rng=np.random.default_rng(1))


def test_progress_bar_runs():
    env = envs.make_env(small_grid())
    learned = q_learning(env, n_episodes=3, gamma=0.9, alpha=0.5, rng=np.random.default_rng(0),
                         progress=True)
    assert learned.history.shape == (3,)


def test_evaluate_policy():
    mdp = envs.gridworld(["S..G"], noise=0.0, gamma=1.0)
    hist = evaluate_policy(envs.make_env(mdp), np.full(4, EAST), n_episodes=5,
                           rng=np.random.default_rng(0))
    assert_array_equal(hist["length"], 3)
    assert_allclose(hist["return"], 1.0)
    assert hist["terminated"].all()


# -- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize("learner", LEARNERS)
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": -0.1}, r"alpha must lie in \[0, 1\]"),
        ({"alpha": float("nan")}, "alpha"),
        ({"alpha": linear_decay(2.0, 0.1, 10)}, "alpha must lie in"),
        ({"gamma": 1.5}, r"gamma must lie in \[0, 1\]"),
        ({"gamma": -0.1}, r"gamma must lie in \[0, 1\]"),
        ({"epsilon": 1.2}, r"epsilon must lie in \[0, 1\]"),
        ({"epsilon": exponential_decay(1.0, -0.5, 0.1)}, "epsilon must lie in"),
        ({"exploration": "softmax", "temperature": 0.0}, "temperature must lie in"),
        ({"exploration": "greedy"}, "exploration must be one of"),
        ({"n_episodes": -3}, "n_episodes"),
        ({"Q0": np.zeros((3, 4))}, "Q0 must have shape"),
    ],
)
def test_learners_bad_input(learner, kwargs, match):
    args = {"n_episodes": 2, "gamma": 0.9, "alpha": 0.1, "rng": np.random.default_rng(0)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        learner(envs.make_env(small_grid()), **args)


@pytest.mark.parametrize("learner", LEARNERS)
def test_learners_reject_non_discrete_spaces(learner):
    with pytest.raises(TypeError, match="Discrete observation and action spaces"):
        learner(gym.make("CartPole-v1"), n_episodes=1, gamma=0.9, alpha=0.1,
                rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="Discrete"):
        learner(gym.make("MountainCarContinuous-v0"), n_episodes=1, gamma=0.9, alpha=0.1,
                rng=np.random.default_rng(0))


def test_factory_must_keep_the_spaces():
    small, other = envs.make_env(small_grid()), envs.make_env(envs.little_mdp())
    with pytest.raises(ValueError, match="episode 2 has 3 states"):
        q_learning(lambda ep: small if ep < 2 else other, n_episodes=4, gamma=0.9, alpha=0.1,
                   rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="not a gymnasium.Env"):
        q_learning(lambda ep: "maze", n_episodes=1, gamma=0.9, alpha=0.1,
                   rng=np.random.default_rng(0))


def test_a_function_schedule_is_checked_as_it_goes():
    env = envs.make_env(small_grid())
    with pytest.raises(ValueError, match=r"epsilon must lie in \[0, 1\]; got 1.5 at t = 3"):
        q_learning(env, n_episodes=10, gamma=0.9, alpha=0.1,
                   epsilon=lambda ep: 0.1 if ep < 3 else 1.5, rng=np.random.default_rng(0))


# -- schedules -------------------------------------------------------------------------------
def test_linear_decay_is_the_decks_formula():
    """The Aguzzi deck: epsilon = max(epsilon_min, epsilon_max - t / epsilon_decay)."""
    s = linear_decay(1.0, 0.05, 200)
    for t in [0, 1, 57, 189, 190, 191, 1000]:
        assert_allclose(s(t), max(0.05, 1.0 - t / 200))
    assert s(0) == 1.0 and s(190) == pytest.approx(0.05) and s(10_000) == 0.05
    assert s.per == "episode" and isinstance(s, Schedule)
    # the alternative parameter: reach end at t = n
    by_n = linear_decay(1.0, 0.1, n=90)
    assert_allclose([by_n(0), by_n(45), by_n(90), by_n(91)], [1.0, 0.55, 0.1, 0.1])
    assert_allclose(by_n.decay, 100.0)
    assert linear_decay(0.3, 0.3, n=5)(7) == 0.3
    with pytest.raises(ValueError, match="exactly one"):
        linear_decay(1.0, 0.1)
    with pytest.raises(ValueError, match="exactly one"):
        linear_decay(1.0, 0.1, 10, n=10)
    with pytest.raises(ValueError, match="goes down"):
        linear_decay(0.1, 1.0, 10)
    with pytest.raises(ValueError, match="decay must be positive"):
        linear_decay(1.0, 0.1, 0)


def test_exponential_decay_is_the_decks_formula():
    """The Aguzzi deck: epsilon = epsilon_min + (epsilon_max - epsilon_min) * exp(-lambda t)."""
    s = exponential_decay(1.0, 0.01, 0.005, per="step")
    for t in [0, 1, 100, 1000, 10_000]:
        assert_allclose(s(t), 0.01 + 0.99 * math.exp(-0.005 * t))
    assert s.per == "step"
    assert s(0) == 1.0 and s(10**7) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="rate"):
        exponential_decay(1.0, 0.0, -1.0)


def test_inverse_count_and_constant():
    """alpha = 1 / (1 + n(s, a)): the SCOOL deck and the topic notes."""
    s = inverse_count()
    assert [s(n) for n in range(4)] == [1.0, 0.5, 1 / 3, 0.25]
    assert s.per == "visit"
    assert_allclose(inverse_count(0.5)(3), 0.5)
    c = constant(0.1)
    assert c(0) == c(10**6) == 0.1 and c.bounds() == (0.1, 0.1)
    with pytest.raises(ValueError, match="per must be one of"):
        constant(0.1, per="minute")
    with pytest.raises(ValueError, match="power"):
        inverse_count(0.0)


def test_as_schedule():
    assert as_schedule(0.3, name="alpha", low=0, high=1) == Constant(0.3)
    s = as_schedule(lambda t: 0.5 / (1 + t), name="alpha", low=0, high=1)
    assert s.per == "episode" and s(1) == 0.25
    with pytest.raises(TypeError, match="alpha must be a number"):
        as_schedule(True, name="alpha", low=0, high=1)
    with pytest.raises(ValueError, match="temperature must lie in"):
        as_schedule(exponential_decay(1.0, 0.0, 0.1), name="temperature", low=0.0,
                    high=math.inf, low_open=True)
    assert as_schedule(inverse_count(), name="temperature", low=0.0, high=math.inf,
                       low_open=True).per == "visit"


def test_a_factory_making_a_new_env_every_episode_is_reproducible():
    """Each new env object is seeded from rng on its first reset (none is left unseeded,
    even when Python reuses the id of a discarded one)."""
    def fresh(ep):
        return gym.make("FrozenLake-v1")

    a = q_learning(fresh, n_episodes=60, gamma=0.99, alpha=0.1, rng=np.random.default_rng(3))
    b = q_learning(fresh, n_episodes=60, gamma=0.99, alpha=0.1, rng=np.random.default_rng(3))
    assert_array_equal(a.history, b.history)
    assert_array_equal(a.Q, b.Q)
