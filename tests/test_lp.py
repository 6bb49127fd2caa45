"""Tests for rl101.lp: primal and dual LPs against an exact policy iteration written here."""

from __future__ import annotations

import numpy as np
import pulp
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings

from rl101 import envs
from rl101.lp import solve_lp, trap_states
from rl101.mdp import MDP, random_mdp
from rl101.testing import episodic_mdps, mdps

LP_SETTINGS = settings(max_examples=25, deadline=None,
                       suppress_health_check=[HealthCheck.too_slow])


# -------------------------------------------------------------------------------------------
# reference: Howard's policy iteration with exact (dense) linear solves, independent of rl101.dp
# -------------------------------------------------------------------------------------------
def reference_optimum(mdp: MDP) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``V*`` (S,) and ``Q*`` (S, A); every policy must terminate when gamma = 1."""
    S = mdp.n_states
    P, r, g = mdp.dense_P(), mdp.r, mdp.gamma
    live = np.flatnonzero(~mdp.terminal)
    pi = np.zeros(S, dtype=int)
    for _ in range(1000):
        V = np.zeros(S)
        P_pi = P[live, pi[live]][:, live]
        V[live] = np.linalg.solve(np.eye(len(live)) - g * P_pi, r[live, pi[live]])
        Q = r + g * P @ V
        Q[mdp.terminal] = 0.0
        keep = Q[np.arange(S), pi] >= Q.max(axis=1) - 1e-12
        new = np.where(keep, pi, Q.argmax(axis=1))
        if np.array_equal(new, pi):
            return V, Q
        pi = new
    raise AssertionError("reference policy iteration did not converge")


def check_solution(mdp: MDP, sol, *, what: str) -> None:
    V_ref, Q_ref = reference_optimum(mdp)
    scale = 1.0 + np.abs(V_ref).max()
    np.testing.assert_allclose(
        sol.V, V_ref, rtol=0, atol=1e-6 * scale,
        err_msg=f"{what}: LP values differ from V* (policy iteration)",
    )
    S = mdp.n_states
    pi = np.asarray(sol.pi)
    assert pi.shape == (S,) and np.issubdtype(pi.dtype, np.integer)
    live = ~mdp.terminal
    chosen = Q_ref[np.arange(S), pi]
    np.testing.assert_allclose(
        chosen[live], Q_ref.max(axis=1)[live], rtol=0, atol=1e-6 * scale,
        err_msg=f"{what}: the LP policy picks an action that is not optimal (Q*(s, pi(s)) < "
        "max_a Q*(s, a))",
    )
    assert sol.info["status"] == "Optimal"


# -------------------------------------------------------------------------------------------
# property tests on random MDPs
# -------------------------------------------------------------------------------------------
@LP_SETTINGS
@given(mdp=mdps(min_states=2, max_states=8, max_actions=4))
def test_primal_and_dual_match_policy_iteration(mdp):
    primal = solve_lp(mdp)
    dual = solve_lp(mdp, dual=True)
    check_solution(mdp, primal, what=f"primal on {mdp}")
    check_solution(mdp, dual, what=f"dual on {mdp}")
    # strong duality: both objectives equal sum_x V*(x) over non-terminal states
    V_ref, _ = reference_optimum(mdp)
    np.testing.assert_allclose(primal.info["objective"], dual.info["objective"],
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(dual.info["objective"], V_ref.sum(), rtol=1e-6, atol=1e-6)
    xi = dual.info["xi"]
    assert xi.shape == mdp.shape
    assert np.all(xi >= -1e-9)
    np.testing.assert_array_equal(xi[mdp.terminal], 0.0)


@LP_SETTINGS
@given(mdp=episodic_mdps(max_states=8, max_actions=4))
def test_gamma_one_episodic(mdp):
    assert mdp.gamma == 1.0
    check_solution(mdp, solve_lp(mdp), what=f"primal on {mdp}")
    check_solution(mdp, solve_lp(mdp, dual=True), what=f"dual on {mdp}")


@LP_SETTINGS
@given(mdp=mdps(min_states=2, max_states=6, max_actions=3, terminal=False))
def test_occupation_measure_total(mdp):
    """Without terminal states the dual's flow constraints sum to sum_x xi = S / (1 - gamma)."""
    xi = solve_lp(mdp, dual=True).info["xi"]
    np.testing.assert_allclose(xi.sum(), mdp.n_states / (1 - mdp.gamma), rtol=1e-6)
    # a basic optimal solution puts its mass on one action per state
    np.testing.assert_array_equal((xi > 1e-9).sum(axis=1), 1)


@pytest.mark.parametrize("dual", [False, True])
def test_dense_and_sparse_agree(dual):
    dense = random_mdp(12, 3, np.random.default_rng(5), gamma=0.8, n_successors=3, n_terminal=2)
    sparse = MDP(sp.csr_array(dense.P_flat), dense.r, dense.gamma, terminal=dense.terminal)
    assert not dense.sparse and sparse.sparse
    a, b = solve_lp(dense, dual=dual), solve_lp(sparse, dual=dual)
    np.testing.assert_allclose(a.V, b.V, rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal(a.pi, b.pi)


@pytest.mark.parametrize("dual", [False, True])
def test_weights_do_not_change_the_optimum(dual):
    mdp = random_mdp(7, 3, np.random.default_rng(3), gamma=0.9)
    w = np.random.default_rng(4).uniform(0.1, 5.0, size=7)
    plain, weighted = solve_lp(mdp, dual=dual), solve_lp(mdp, dual=dual, weights=w)
    np.testing.assert_allclose(weighted.V, plain.V, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(weighted.info["objective"], w @ plain.V, rtol=1e-6)


# -------------------------------------------------------------------------------------------
# the lectures' MDPs
# -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dual", [False, True])
def test_little_mdp(dual):
    mdp = envs.little_mdp()
    sol = solve_lp(mdp, dual=dual)
    g = mdp.gamma
    # the optimal policy goes round the cycle 0 -a-> 1 -a-> 2 -a-> 0, paying 1 every 3 steps
    V_star = np.array([g**2, g, 1.0]) / (1 - g**3)
    np.testing.assert_allclose(sol.V, V_star, rtol=1e-6,
                               err_msg="V* of the little MDP is (0.81, 0.9, 1) / (1 - 0.9^3)")
    np.testing.assert_array_equal(sol.pi, [0, 0, 0])
    np.testing.assert_allclose(sol.V[2], 1 / (1 - 0.9**3), rtol=1e-6)
    # occupation measure (the dual's variables, the primal's shadow prices): started once
    # from each state, the cycle visits every state 1 + g + g^2 + ... = 1 / (1 - g) times
    xi = np.zeros((3, 3))
    xi[:, 0] = 1 / (1 - g)
    np.testing.assert_allclose(sol.info["xi"], xi, rtol=1e-6, atol=1e-9)
    if dual:  # and the dual's shadow prices are V*
        np.testing.assert_allclose(sol.info["prices"], V_star, rtol=1e-6)


@pytest.mark.parametrize("dual", [False, True])
def test_dice21(dual):
    mdp = envs.dice21()
    sol = solve_lp(mdp, dual=dual)
    check_solution(mdp, sol, what="dice21")
    assert sol.V[mdp.terminal].tolist() == [0.0]
    score = np.arange(1, 22)
    # stopping at 21 is the only sensible move; stopping is worth at least the score
    assert sol.pi[20] == 1
    assert np.all(sol.V[:21] >= score - 1e-6)


def test_all_terminal():
    P = np.ones((1, 2, 1))
    mdp = MDP(P, np.zeros((1, 2, 1)), 1.0, terminal=[True])
    for dual in (False, True):
        sol = solve_lp(mdp, dual=dual)
        np.testing.assert_array_equal(sol.V, [0.0])


def test_zero_discount_is_greedy_on_reward():
    mdp = random_mdp(5, 3, np.random.default_rng(9), gamma=0.0)
    for dual in (False, True):
        sol = solve_lp(mdp, dual=dual)
        np.testing.assert_allclose(sol.V, mdp.r.max(axis=1), rtol=1e-7, atol=1e-7)


# -------------------------------------------------------------------------------------------
# termination structure and errors
# -------------------------------------------------------------------------------------------
def _loop_or_quit(loop_reward: float) -> MDP:
    """State 0: action 0 loops on 0 paying ``loop_reward``, action 1 quits to terminal 1
    paying -1; gamma = 1."""
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = 1.0
    P[1, :, 1] = 1.0
    R = np.zeros((2, 2, 2))
    R[0, 0, 0] = loop_reward
    R[0, 1, 1] = -1.0
    return MDP(P, R, 1.0, terminal=[False, True])


def test_trap_states():
    trap, stay = trap_states(envs.dice21())
    assert not trap.any() and not stay.any()
    trap, stay = trap_states(envs.little_mdp())
    assert trap.all() and stay.all()
    trap, stay = trap_states(_loop_or_quit(0.0))
    np.testing.assert_array_equal(trap, [True, False])
    np.testing.assert_array_equal(stay, [[True, False], [False, False]])


@pytest.mark.parametrize("loop_reward", [0.0, 1.0])
@pytest.mark.parametrize("dual", [False, True])
def test_gamma_one_non_terminating_loop_is_an_error(loop_reward, dual):
    # reward 0: the LP would return -1 (the least solution of V >= TV) although looping
    # forever is worth 0; reward 1: the LP is unbounded. Both are refused up front.
    with pytest.raises(ValueError, match="from state 0 .* action 0"):
        solve_lp(_loop_or_quit(loop_reward), dual=dual)


@pytest.mark.parametrize("dual", [False, True])
def test_gamma_one_costly_loop_is_fine(dual):
    # every step of the loop costs 0.5: quitting (-1) beats looping forever (-inf)
    sol = solve_lp(_loop_or_quit(-0.5), dual=dual)
    np.testing.assert_allclose(sol.V, [-1.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(sol.pi[:1], [1])


def test_gamma_one_without_terminal_states():
    with pytest.raises(ValueError, match="no terminal state"):
        solve_lp(envs.little_mdp().with_gamma(1.0))


def test_bad_inputs():
    mdp = envs.little_mdp()
    with pytest.raises(TypeError, match="MDP"):
        solve_lp(mdp.P)
    with pytest.raises(ValueError, match="weights must have shape"):
        solve_lp(mdp, weights=np.ones(2))
    with pytest.raises(ValueError, match="positive"):
        solve_lp(mdp, weights=[1.0, 0.0, 1.0])


class _FailingSolver(pulp.LpSolver):
    """A stand-in solver that reports the problem infeasible without solving it."""

    def available(self):
        return True

    def actualSolve(self, lp, **kwargs):
        lp.assignStatus(pulp.LpStatusInfeasible)
        return lp.status


@pytest.mark.parametrize("dual", [False, True])
def test_solver_status_is_checked(dual):
    with pytest.raises(ValueError, match="'Infeasible'"):
        solve_lp(envs.little_mdp(), dual=dual, solver=_FailingSolver())
