"""rl101.dp on hypothesis-drawn random MDPs: agreement of methods and the operators' properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rl101.dp import (
    bellman_expectation,
    bellman_optimality,
    greedy_policy,
    policy_evaluation,
    policy_iteration,
    q_from_v,
    stop_threshold,
    value_iteration,
)
from rl101.mdp import MDP, random_mdp
from rl101.testing import episodic_mdps, mdps, policies

FAST = settings(max_examples=40, deadline=None)


def assert_optimal_up_to_ties(mdp, pi, V_star, atol=1e-6):
    """pi is optimal if every chosen action attains max_a Q*(s, a) (ties allowed)."""
    Q = q_from_v(mdp, V_star)
    chosen = Q[np.arange(mdp.n_states), pi]
    np.testing.assert_allclose(chosen, Q.max(axis=1), atol=atol)


@FAST
@given(st.data())
def test_linear_equals_iterative_within_the_stop_rule_bound(data):
    mdp = data.draw(mdps())
    policy = data.draw(policies(mdp))
    exact = policy_evaluation(mdp, policy, method="linear")
    tol = 1e-6
    V, info = policy_evaluation(mdp, policy, method="iterative", tol=tol, return_info=True)
    # Puterman thm 6.3.1: the stop rule puts the estimate within eps/2 of V^pi
    assert np.max(np.abs(V - exact)) <= tol / 2 + 1e-12
    np.testing.assert_allclose(V, exact, atol=tol)
    assert info["deltas"][-1] < stop_threshold(mdp.gamma, tol)


@FAST
@given(st.data())
def test_value_iteration_equals_policy_iteration(data):
    mdp = data.draw(mdps())
    vi = value_iteration(mdp, tol=1e-9)
    pi = policy_iteration(mdp)
    np.testing.assert_allclose(vi.V, pi.V, atol=1e-8)
    assert_optimal_up_to_ties(mdp, vi.pi, pi.V)
    assert_optimal_up_to_ties(mdp, pi.pi, pi.V)
    # the solution is a fixed point of the optimality operator
    np.testing.assert_allclose(bellman_optimality(mdp, pi.V), pi.V, atol=1e-9)
    np.testing.assert_allclose(policy_evaluation(mdp, pi.pi), pi.V, atol=1e-9)


@FAST
@given(episodic_mdps())
def test_gamma_one_episodic(mdp):
    vi = value_iteration(mdp, tol=1e-10)
    pi = policy_iteration(mdp)
    np.testing.assert_allclose(vi.V, pi.V, atol=1e-7)
    assert np.all(pi.V[mdp.terminal] == 0)
    uniform = np.full(mdp.shape, 1 / mdp.n_actions)
    np.testing.assert_allclose(
        policy_evaluation(mdp, uniform, method="iterative", tol=1e-10),
        policy_evaluation(mdp, uniform),
        atol=1e-8,
    )


@FAST
@given(st.data())
def test_operators_are_gamma_contractions_and_monotone(data):
    mdp = data.draw(mdps())
    policy = data.draw(policies(mdp))
    rng = np.random.default_rng(data.draw(st.integers(0, 10**6)))
    U, W = rng.normal(size=(2, mdp.n_states)) * 10
    U[mdp.terminal] = W[mdp.terminal] = 0
    for T in (lambda V: bellman_optimality(mdp, V), lambda V: bellman_expectation(mdp, policy, V)):
        lhs = np.max(np.abs(T(U) - T(W)))
        assert lhs <= mdp.gamma * np.max(np.abs(U - W)) + 1e-9
        low = np.minimum(U, W)
        assert np.all(T(low) <= T(U) + 1e-9)


@FAST
@given(st.data())
def test_policy_improvement_never_hurts(data):
    mdp = data.draw(mdps())
    policy = data.draw(policies(mdp))
    V = policy_evaluation(mdp, policy)
    V_new = policy_evaluation(mdp, greedy_policy(mdp, V))
    assert np.all(V_new >= V - 1e-9)


@FAST
@given(mdps())
def test_policy_iteration_values_increase(mdp):
    sol = policy_iteration(mdp)
    for before, after in zip(sol.info["values"], sol.info["values"][1:]):
        assert np.all(after >= before - 1e-9)


@FAST
@given(mdps(gamma=0.0))
def test_gamma_zero_is_the_immediate_reward(mdp):
    sol = value_iteration(mdp)
    assert sol.info["n_iter"] == 1
    np.testing.assert_allclose(sol.V, np.where(mdp.terminal, 0, mdp.r.max(axis=1)))
    np.testing.assert_allclose(policy_iteration(mdp).V, sol.V)


def test_value_iteration_history_contracts():
    mdp = random_mdp(20, 3, np.random.default_rng(1), gamma=0.8)
    sol = value_iteration(mdp, tol=1e-8, keep_history=True)
    d = np.array(sol.info["deltas"])
    assert len(sol.info["history"]) == len(d) == sol.info["n_iter"]
    assert np.all(d[1:] <= 0.8 * d[:-1] + 1e-12)
    np.testing.assert_allclose(sol.info["history"][-1], sol.V)


def test_sparse_equals_dense_on_a_larger_mdp():
    rng = np.random.default_rng(7)
    sparse = random_mdp(3000, 4, rng, n_successors=6, n_terminal=10, sparse=True, gamma=0.95)
    dense = MDP(sparse.dense_P(), sparse.r, 0.95, terminal=sparse.terminal)
    a, b = value_iteration(sparse, tol=1e-8), value_iteration(dense, tol=1e-8)
    np.testing.assert_allclose(a.V, b.V, atol=1e-9)
    np.testing.assert_array_equal(a.pi, b.pi)
    uniform = np.full((3000, 4), 0.25)
    np.testing.assert_allclose(
        policy_evaluation(sparse, uniform), policy_evaluation(dense, uniform), atol=1e-9
    )


def test_ties_are_broken_towards_the_lowest_index():
    P = np.zeros((2, 3, 2))
    P[:, :, 1] = 1.0
    P[0, 2] = [1.0, 0.0]  # action 2 loops on state 0 forever (worse)
    R = np.zeros((2, 3, 2))
    R[0, 0, 1] = R[0, 1, 1] = 1.0  # actions 0 and 1 tie
    mdp = MDP(P, R, 0.9, terminal=[False, True])
    V = policy_iteration(mdp).V
    assert greedy_policy(mdp, V)[0] == 0
    np.testing.assert_allclose(greedy_policy(mdp, V, ties="uniform")[0], [0.5, 0.5, 0.0])
    # policy iteration keeps a tied current action rather than cycling
    assert policy_iteration(mdp, policy=[1, 0]).pi[0] == 1
    with pytest.raises(ValueError, match="ties"):
        greedy_policy(mdp, V, ties="random")


def test_gamma_one_errors():
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[1, 0, 0] = 1.0  # action 0 shuttles 0 <-> 1 forever
    P[0, 1, 2] = P[1, 1, 2] = 1.0  # action 1 ends the episode
    P[2, :, 2] = 1.0
    R = np.zeros((3, 2, 3))
    R[:, 1, 2] = 1.0
    R[2] = 0
    mdp = MDP(P, R, 1.0, terminal=[False, False, True])
    with pytest.raises(ValueError, match="never terminates from state 0"):
        policy_evaluation(mdp, [0, 0, 0])
    with pytest.raises(ValueError, match="never terminates"):
        policy_evaluation(mdp, [0, 0, 0], method="iterative")
    np.testing.assert_allclose(policy_evaluation(mdp, [1, 1, 0]), [1, 1, 0])
    np.testing.assert_allclose(policy_iteration(mdp, policy=[1, 1, 0]).V, [1, 1, 0])
    no_terminal = random_mdp(3, 2, np.random.default_rng(0), gamma=1.0)
    with pytest.raises(ValueError, match="episodic"):
        value_iteration(no_terminal)
    with pytest.raises(ValueError, match="no terminal state"):
        policy_evaluation(no_terminal, [0, 0, 0])


def test_bad_arguments():
    mdp = random_mdp(3, 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="method"):
        policy_evaluation(mdp, [0, 0, 0], method="magic")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        policy_evaluation(mdp, [0, 0])
    with pytest.raises(ValueError, match="tol must be positive"):
        value_iteration(mdp, tol=0)
    with pytest.raises(ValueError, match="did not meet its stopping rule in 3 sweeps"):
        value_iteration(mdp.with_gamma(0.99), tol=1e-12, max_iter=3)


# -- Q-value iteration: the full-backup counterpart of Q-learning ---------------------------
@FAST
@given(st.data())
def test_q_value_iteration_matches_value_iteration(data):
    """max_a Q_k is value iteration's V_k sweep for sweep: the same values, Q* = q_from_v(V*),
    and the stopping sweep of value iteration or the next one."""
    from rl101.dp import q_value_iteration

    mdp = data.draw(st.one_of(mdps(), episodic_mdps()))
    q = q_value_iteration(mdp, tol=1e-9)
    exact = policy_iteration(mdp)
    np.testing.assert_allclose(q.V, exact.V, atol=1e-8)
    np.testing.assert_allclose(q.info["Q"], q_from_v(mdp, exact.V), atol=1e-8)
    assert_optimal_up_to_ties(mdp, q.pi, exact.V)
    assert q.info["deltas"][-1] < q.info["threshold"]
    # |V_{k+1} - V_k| <= |Q_{k+1} - Q_k| <= gamma |V_k - V_{k-1}|: the same sweep or one later
    n_vi = value_iteration(mdp, tol=1e-9).info["n_iter"]
    assert n_vi <= q.info["n_iter"] <= n_vi + 1


def test_q_value_iteration_on_the_little_mdp():
    """Q*(x, a) of "my little MDP": V* = (0.81, 0.9, 1) / (1 - 0.9^3), and from 2 the paying
    move a is worth 1 + 0.9 V*(0) while staying (b, c) is worth 0.9 V*(2)."""
    from rl101 import envs
    from rl101.dp import q_value_iteration

    mdp = envs.little_mdp()
    q = q_value_iteration(mdp)
    V_star = np.array([0.81, 0.9, 1.0]) / (1 - 0.9**3)
    np.testing.assert_allclose(q.V, V_star, atol=1e-6)
    Q = q.info["Q"]
    np.testing.assert_allclose(Q[2], [1 + 0.9 * V_star[0], 0.9 * V_star[2], 0.9 * V_star[2]],
                               atol=1e-6)
    np.testing.assert_array_equal(q.pi, [0, 0, 0])
    assert q.info["n_iter"] == value_iteration(mdp).info["n_iter"]


def test_q_value_iteration_rejects_gamma_one_without_terminal_states():
    from rl101.dp import q_value_iteration

    with pytest.raises(ValueError, match="episodic"):
        q_value_iteration(random_mdp(3, 2, np.random.default_rng(0), gamma=1.0))
