"""Tests of rl101.td: TD(0), model-based learning from episodes, sample-based evaluation; and
the random walks of rl101.envs.walks they are checked on."""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

from rl101 import envs
from rl101.dp import policy_evaluation
from rl101.envs import RIGHT, UP
from rl101.schedules import inverse_count
from rl101.td import (
    collect_episodes,
    model_based,
    model_based_mdp,
    sample_based_evaluation,
    td0,
    td0_update,
)

WALK_POLICY = np.ones((7, 1))  # the 5-state walk has one action


def seeds(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


# -- the random walks ----------------------------------------------------------------------
@pytest.mark.parametrize("n", [5, 19])
def test_random_walk_true_values(n):
    mdp = envs.random_walk(n)
    assert mdp.shape == (n + 2, 1) and mdp.gamma == 1.0
    assert_array_equal(np.flatnonzero(mdp.terminal), [0, n + 1])
    assert mdp.initial[n // 2 + 1] == 1.0
    V = policy_evaluation(mdp, np.zeros(n + 2, dtype=int))
    assert_allclose(V[1:-1], np.arange(1, n + 1) / (n + 1), atol=1e-12)
    assert_allclose(envs.random_walk_values(n), V, atol=1e-12)


def test_random_walk_variants():
    # Sutton & Barto's example 7.1 pays -1 on the left: V(i) = 2 i / 20 - 1
    mdp = envs.random_walk(19, left_reward=-1.0)
    V = policy_evaluation(mdp, np.zeros(21, dtype=int))
    assert_allclose(V[1:-1], 2 * np.arange(1, 20) / 20 - 1, atol=1e-12)
    assert_allclose(envs.random_walk_values(19, left_reward=-1.0), V, atol=1e-12)
    # two deterministic actions; the uniform policy is the random walk
    ctl = envs.random_walk(5, controllable=True)
    assert ctl.actions == ["left", "right"]
    assert_allclose(policy_evaluation(ctl, np.full((7, 2), 0.5)), envs.random_walk_values(5),
                    atol=1e-12)
    assert envs.random_walk(5).states[1:6] == list("ABCDE")
    with pytest.raises(ValueError, match="n >= 1"):
        envs.random_walk(0)


def test_random_walk_envs_registered():
    for n in (5, 19):
        env = gym.make(f"rl101/RandomWalk{n}-v0")
        assert env.observation_space == gym.spaces.Discrete(n + 2)
        s, _ = env.reset(seed=0)
        assert s == n // 2 + 1


# -- TD(0) ---------------------------------------------------------------------------------
def test_td0_update_deck_example():
    """The Lecture 13 deck, after CS188: gamma = 1, alpha = 1/2, V(D) = 8; B -east-> C (-2) then
    C -east-> D (-2) give V(B) = -1, then V(C) = 3."""
    A, B, C, D, E = range(5)
    V = np.array([0.0, 0.0, 0.0, 8.0, 0.0])
    V1 = td0_update(V, B, -2.0, C, False, alpha=0.5, gamma=1.0)
    assert_allclose(V1, [0, -1, 0, 8, 0])
    V2 = td0_update(V1, C, -2.0, D, False, alpha=0.5, gamma=1.0)
    assert_allclose(V2, [0, -1, 3, 8, 0])
    assert_allclose(V, [0, 0, 0, 8, 0])  # pure: the input is untouched
    # a terminal transition does not bootstrap
    assert_allclose(td0_update(V, C, 1.0, D, True, alpha=0.5, gamma=1.0)[C], 0.5)


def test_td0_converges_on_the_random_walk():
    """Sutton & Barto example 6.2: TD(0) with alpha = 0.05 reaches V(i) = i / 6.

    20 independent runs of 300 episodes; the per-run spread is about 0.035 (constant step
    size noise), so the mean of 20 runs is within ~0.008 (one standard error) of the truth;
    we allow 0.03, about 4 standard errors."""
    env = envs.make_env(envs.random_walk(5))
    runs = np.array([td0(env, WALK_POLICY, n_episodes=300, gamma=1.0, alpha=0.05, rng=rng)
                     for rng in seeds(0, 20)])
    truth = envs.random_walk_values(5)
    se = runs.std(axis=0, ddof=1) / np.sqrt(len(runs))
    assert se[1:-1].max() < 0.012
    assert_allclose(runs.mean(axis=0), truth, atol=0.03)
    assert_allclose(runs[:, [0, 6]], 0.0)  # terminal states keep V0 = 0


def test_td0_with_visit_count_step_size_and_policies():
    """alpha = 1 / (1 + n(s)) (a schedule per visit), a callable policy, and a stochastic
    (S, A) policy on the controllable walk all evaluate the same random walk."""
    truth = envs.random_walk_values(5)
    walk = envs.make_env(envs.random_walk(5))
    V = np.mean([td0(walk, WALK_POLICY, n_episodes=400, gamma=1.0, alpha=inverse_count(0.6),
                     rng=rng) for rng in seeds(1, 8)], axis=0)
    assert_allclose(V, truth, atol=0.05)
    ctl = envs.make_env(envs.random_walk(5, controllable=True))
    V = np.mean([td0(ctl, np.full((7, 2), 0.5), n_episodes=300, gamma=1.0, alpha=0.05,
                     rng=rng) for rng in seeds(2, 8)], axis=0)
    assert_allclose(V, truth, atol=0.05)

    def coin(s, rng):
        return int(rng.integers(2))

    V = np.mean([td0(ctl, coin, n_episodes=300, gamma=1.0, alpha=0.05, rng=rng)
                 for rng in seeds(3, 8)], axis=0)
    assert_allclose(V, truth, atol=0.05)


def test_td0_reproducible_and_callback():
    env = envs.make_env(envs.random_walk(5))
    seen = []
    a = td0(env, WALK_POLICY, n_episodes=30, gamma=1.0, alpha=0.1, rng=np.random.default_rng(7),
            callback=lambda ep, V: seen.append((ep, V)))
    b = td0(env, WALK_POLICY, n_episodes=30, gamma=1.0, alpha=0.1, rng=np.random.default_rng(7))
    c = td0(env, WALK_POLICY, n_episodes=30, gamma=1.0, alpha=0.1, rng=np.random.default_rng(8))
    assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert [ep for ep, _ in seen] == list(range(30))
    assert_array_equal(seen[-1][1], a)
    seen[-1][1][:] = 99.0  # the callback gets a copy
    assert not np.any(a == 99.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": -0.1}, r"alpha must lie in \[0, 1\]"),
        ({"alpha": 1.5}, r"alpha must lie in \[0, 1\]"),
        ({"gamma": 1.01}, r"gamma must lie in \[0, 1\]"),
        ({"gamma": -0.5}, r"gamma must lie in \[0, 1\]"),
        ({"n_episodes": 0}, "n_episodes must be a positive integer"),
        ({"policy": np.ones((6, 1))}, "shape"),
        ({"policy": np.full((7, 1), 0.5)}, "sums to"),
        ({"V0": np.zeros(3)}, "V0 must have shape"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_td0_bad_input(kwargs, match):
    args = {"policy": WALK_POLICY, "n_episodes": 5, "gamma": 1.0, "alpha": 0.1,
            "rng": np.random.default_rng(0)}
    args.update(kwargs)
    policy = args.pop("policy")
    with pytest.raises(ValueError, match=match):
        td0(envs.make_env(envs.random_walk(5)), policy, **args)


def test_td0_rejects_non_discrete_spaces():
    with pytest.raises(TypeError, match="Discrete observation and action spaces"):
        td0(gym.make("CartPole-v1"), lambda s, rng: 0, n_episodes=1, gamma=1.0, alpha=0.1,
            rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="gymnasium.Env"):
        td0("FrozenLake-v1", WALK_POLICY, n_episodes=1, gamma=1.0, alpha=0.1,
            rng=np.random.default_rng(0))


def test_td0_truncation_bootstraps():
    """max_steps cuts an episode without treating the last state as terminal."""
    env = envs.make_env(envs.gridworld(["S..G"], noise=0.0, gamma=1.0))
    V = td0(env, np.full(4, RIGHT), n_episodes=1, gamma=1.0, alpha=1.0,
            rng=np.random.default_rng(0), V0=np.array([0.0, 5.0, 0.0, 0.0]), max_steps=1)
    assert_allclose(V, [5.0, 5.0, 0.0, 0.0])  # V(0) <- 0 + V(1); nothing else happened


# -- model-based learning: the Lecture 13 deck's four episodes ----------------------------------
STATES = ["A", "B", "C", "D", "E", "x"]
ACTIONS = ["north", "east", "exit"]
DECK_EPISODES = [
    [("B", "east", -1, "C"), ("C", "east", -1, "D"), ("D", "exit", +10, "x")],  # episode 1
    [("B", "east", -1, "C"), ("C", "east", -1, "D"), ("D", "exit", +10, "x")],  # episode 2
    [("E", "north", -1, "C"), ("C", "east", -1, "D"), ("D", "exit", +10, "x")],  # episode 3
    [("E", "north", -1, "C"), ("C", "east", -1, "A"), ("A", "exit", -10, "x")],  # episode 4
]


def test_model_based_reproduces_the_deck():
    T, R, N = model_based(DECK_EPISODES, states=STATES, actions=ACTIONS)
    s, a = STATES.index, ACTIONS.index
    assert T.shape == R.shape == N.shape == (6, 3, 6)
    assert_allclose(T[s("B"), a("east"), s("C")], 1.00)
    assert_allclose(T[s("C"), a("east"), s("D")], 0.75)
    assert_allclose(T[s("C"), a("east"), s("A")], 0.25)
    assert_allclose(T[s("D"), a("exit"), s("x")], 1.00)
    assert_allclose(T[s("E"), a("north"), s("C")], 1.00)
    assert_allclose(R[s("B"), a("east"), s("C")], -1.0)
    assert_allclose(R[s("C"), a("east"), s("D")], -1.0)
    assert_allclose(R[s("D"), a("exit"), s("x")], 10.0)
    assert_allclose(R[s("A"), a("exit"), s("x")], -10.0)
    assert N[s("C"), a("east")].sum() == 4 and N.sum() == 12
    # rows never tried carry no probability
    assert_allclose(T[s("B"), a("north")], 0.0)
    visited = N.sum(axis=2) > 0
    assert_allclose(T.sum(axis=2)[visited], 1.0)


def test_model_based_mdp_is_solvable():
    """"Solve for values as if the learned model were correct": with gamma = 1, the deck's
    policy (B, C east; E north; A, D exit) has V(D) = 10, V(A) = -10,
    V(C) = -1 + 0.75 * 10 + 0.25 * (-10) = 4, V(B) = V(E) = 3."""
    mdp = model_based_mdp(DECK_EPISODES, gamma=1.0, states=STATES, actions=ACTIONS)
    assert_array_equal(mdp.terminal, [False, False, False, False, False, True])  # x
    s, a = STATES.index, ACTIONS.index
    assert_allclose(mdp.P[s("B"), a("north"), s("B")], 1.0)  # never tried: a self-loop
    assert_allclose(mdp.r[s("B"), a("north")], 0.0)
    pi = np.array([a("exit"), a("east"), a("east"), a("exit"), a("north"), 0])
    V = policy_evaluation(mdp, pi)
    assert_allclose(V, [-10, 3, 4, 10, 3, 0])


def test_model_based_input_forms():
    idx = [[(STATES.index(s), ACTIONS.index(a), r, STATES.index(s2)) for s, a, r, s2 in ep]
           for ep in DECK_EPISODES]
    T1, R1, N1 = model_based(DECK_EPISODES, states=STATES, actions=ACTIONS)
    T2, R2, N2 = model_based(idx, 6, 3)
    assert_array_equal(N1, N2)
    assert_allclose(T1, T2)
    # shapes inferred from the data: states 0..5 and actions 0..2 are seen
    assert model_based(idx)[0].shape == (6, 3, 6)

    class Episode(NamedTuple):  # the shape of rl101.mc.Episode
        states: np.ndarray
        actions: np.ndarray
        rewards: np.ndarray

    eps = [Episode(np.array([t[0] for t in ep] + [ep[-1][3]]), np.array([t[1] for t in ep]),
                   np.array([t[2] for t in ep], dtype=float)) for ep in idx]
    assert_array_equal(model_based(eps, 6, 3)[2], N1)
    # 5-tuples with a done flag mark terminal states
    flagged = [[(*t, i == len(ep) - 1) for i, t in enumerate(ep)] for ep in idx]
    assert model_based_mdp(flagged, 6, 3, gamma=1.0).terminal[5]
    # stochastic rewards are averaged
    _, R, _ = model_based([[(0, 0, 1.0, 1)], [(0, 0, 3.0, 1)]], 2, 1)
    assert_allclose(R[0, 0, 1], 2.0)


@pytest.mark.parametrize(
    ("episodes", "kwargs", "match"),
    [
        ([[("B", "east", -1, "Z")]], {"states": STATES, "actions": ACTIONS}, "unknown state"),
        ([[("B", "fly", -1, "C")]], {"states": STATES, "actions": ACTIONS}, "unknown action"),
        ([[(0, 0, 1.0)]], {}, r"\(s, a, r, s2\)"),
        ([[(0, 0, 1.0, 7)]], {"n_states": 3, "n_actions": 1}, "outside"),
        ([], {}, "no transitions"),
    ],
)
def test_model_based_bad_input(episodes, kwargs, match):
    with pytest.raises(ValueError, match=match):
        model_based(episodes, **kwargs)


@pytest.mark.parametrize(
    ("episodes", "match"),
    [([[(0, 0, "ten", 1)]], "not a number"), ([[("B", "east", -1, "C")]], "not an integer")],
)
def test_model_based_wrong_types(episodes, match):
    with pytest.raises(TypeError, match=match):
        model_based(episodes)


def test_model_based_mdp_rejects_a_terminal_that_is_left():
    with pytest.raises(ValueError, match="terminal"):
        model_based_mdp(DECK_EPISODES, gamma=1.0, states=STATES, actions=ACTIONS,
                        terminal=["C"])


def test_model_learned_from_collected_episodes():
    """Episodes of the uniform policy in the noisy 4x3 grid: T-hat(start, North, .) estimates
    (0.8, 0.1, 0.1) within binomial error."""
    mdp = envs.gridworld("book")
    env = envs.make_env(mdp)
    episodes = collect_episodes(env, np.full((12, 4), 0.25), n_episodes=400,
                                rng=np.random.default_rng(3))
    T, _, N = model_based(episodes, 12, 4)
    start = mdp.state_xy(1, 1, base=1)
    n = N[start, UP].sum()
    assert n > 200
    p = mdp.P[start, UP]
    sigma = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(T[start, UP] - p) <= 4 * sigma + 1e-12)
    learned = model_based_mdp(episodes, 12, 4, gamma=0.9)
    assert learned.terminal[mdp.exits].all()


# -- sample-based policy evaluation ----------------------------------------------------------
def test_sample_based_evaluation_approaches_the_true_value():
    mdp = envs.little_mdp()
    policy = np.full((3, 3), 1 / 3)
    truth = policy_evaluation(mdp, policy)  # (0.61, 0.82, 1.29), the SCOOL deck
    runs = np.array([sample_based_evaluation(mdp, policy, n_samples=200, n_sweeps=80, rng=rng)
                     for rng in seeds(4, 10)])
    assert_allclose(runs.mean(axis=0), truth, atol=0.05)
    # more samples, less noise (the point of averaging)
    few = np.array([sample_based_evaluation(mdp, policy, n_samples=5, n_sweeps=80, rng=rng)
                    for rng in seeds(5, 10)])
    assert few.std(axis=0).mean() > 2 * runs.std(axis=0).mean()
    V, hist = sample_based_evaluation(envs.random_walk(5), np.zeros(7, dtype=int), n_samples=50,
                                      n_sweeps=30, rng=np.random.default_rng(0),
                                      return_history=True)
    assert len(hist) == 30 and V[0] == V[6] == 0.0
    # the first sweep from V = 0 averages the rewards of 50 draws: state E steps into the
    # right end (+1) half the time, a binomial count
    assert stats.binomtest(int(round(hist[0][5] * 50)), 50, 0.5).pvalue > 1e-4


def test_sample_based_evaluation_bad_input():
    with pytest.raises(TypeError, match="MDP"):
        sample_based_evaluation(envs.make_env(envs.little_mdp()), np.ones((3, 3)) / 3,
                                n_samples=1, n_sweeps=1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_samples"):
        sample_based_evaluation(envs.little_mdp(), np.ones((3, 3)) / 3, n_samples=0,
                                n_sweeps=1, rng=np.random.default_rng(0))
