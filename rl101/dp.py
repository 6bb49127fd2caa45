r"""Dynamic programming on a known MDP: policy evaluation, improvement, policy and value iteration.

Everything here is written with the two vectorised operations of :class:`rl101.mdp.MDP`
(:meth:`~rl101.mdp.MDP.backup` and :meth:`~rl101.mdp.MDP.policy_matrix`), so it runs
unchanged on dense ``(S, A, S)`` arrays and on ``scipy.sparse`` MDPs with 10^6 states.
There is no Python loop over states.

Terminal states hold ``V = 0``; with ``gamma = 1`` (episodic problems such as "21 with a dice")
a policy must reach a terminal state from every state, otherwise its value is not defined and a
``ValueError`` says which state never terminates.

Stopping rule (the SCOOL deck, after Puterman 1994, theorem 6.3.1): iterate until

.. math:: \|V_{k+1} - V_k\|_\infty < \epsilon \frac{1 - \gamma}{2 \gamma},

which guarantees that the greedy policy is :math:`\epsilon`-optimal and that the estimate lies
within :math:`\epsilon/2` of the fixed point. With ``gamma = 0`` one sweep is exact; with
``gamma = 1`` the factor vanishes and the rule used is ``delta < tol`` (documented departure).

Reference: Sutton & Barto (2018), sections 4.1-4.4; Howard (1960); Bellman (1957).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from rl101 import _checks as ck
from rl101._checks import as_policy_matrix, check_deterministic
from rl101.mdp import MDP

__all__ = [
    "Solution",
    "policy_evaluation",
    "evaluation_sweeps",
    "bellman_expectation",
    "bellman_optimality",
    "q_from_v",
    "greedy_policy",
    "policy_iteration",
    "value_iteration",
    "value_iteration_sweeps",
    "q_value_iteration",
    "stop_threshold",
    "check_terminates",
    "non_terminating_states",
]


class Solution(NamedTuple):
    """The result of a solver: values ``V`` (S,), a greedy deterministic policy ``pi`` (S,) of
    ints, and ``info``, a dict of diagnostics (iteration counts, residuals, iterates)."""

    V: np.ndarray
    pi: np.ndarray
    info: dict[str, Any]


# -------------------------------------------------------------------------------------------
# helpers
# -------------------------------------------------------------------------------------------
def stop_threshold(gamma: float, tol: float) -> float:
    r"""The decks' stopping threshold :math:`\epsilon (1 - \gamma) / (2 \gamma)` for ``eps=tol``.

    ``inf`` for ``gamma = 0`` (one sweep is exact) and ``tol`` for ``gamma = 1``.
    """
    tol = ck.check_positive(tol, "tol")
    gamma = ck.check_gamma(gamma)
    if gamma == 0:
        return np.inf
    if gamma == 1:
        return float(tol)
    return tol * (1 - gamma) / (2 * gamma)


def _reach(G, sources: np.ndarray) -> np.ndarray:
    """Bool mask (n,) of the nodes reachable in the 0/1 graph ``G`` (n, n) from ``sources``
    (breadth-first search from an extra node linked to every source)."""
    n = G.shape[0]
    link = sp.csr_array(
        (np.ones(len(sources), dtype=np.int8), (np.zeros(len(sources), dtype=int), sources)),
        shape=(1, n + 1),
    )
    H = sp.vstack([sp.hstack([G, sp.csr_array((n, 1), dtype=np.int8)]), link], format="csr")
    seen = np.zeros(n + 1, dtype=bool)
    seen[csgraph.breadth_first_order(H, n, directed=True, return_predecessors=False)] = True
    return seen[:n]


def non_terminating_states(mdp: MDP, P_pi, starts=None) -> np.ndarray:
    """The states, reachable from ``starts`` (default: every state) under ``P_pi`` (S, S),
    from which no terminal state can be reached: where a policy's episodes never end.

    In a finite chain, reaching the terminal set with positive probability from every state is
    the same as reaching it with probability one. Returns the sorted state indices.
    """
    G = (sp.csr_array(P_pi) > 0).astype(np.int8)
    can_end = _reach(sp.csr_array(G.T), np.flatnonzero(mdp.terminal))
    seen = np.ones(mdp.n_states, dtype=bool) if starts is None else _reach(
        G, np.asarray(starts, dtype=int))
    return np.flatnonzero(seen & ~can_end)


def check_terminates(mdp: MDP, P_pi) -> None:
    """Raise ``ValueError`` if some state cannot reach a terminal state under ``P_pi`` (S, S).

    Needed for ``gamma = 1``: the value of a policy that never terminates is undefined (or
    infinite).
    """
    if not mdp.terminal.any():
        raise ValueError(
            "gamma = 1 needs an episodic MDP: this one has no terminal state, so returns do not "
            "converge; use gamma < 1 or mark the terminal states"
        )
    stuck = non_terminating_states(mdp, P_pi)
    if len(stuck):
        s = int(stuck[0])
        raise ValueError(
            f"with gamma = 1 this policy never terminates from state {s} ({mdp.states[s]!r}); "
            f"{len(stuck)} state(s) cannot reach a terminal state, so their value is undefined"
        )


def _sparse_solve(lhs, b: np.ndarray) -> np.ndarray:
    """Solve ``(I - gamma P) x = b`` for a sparse substochastic ``P``.

    A direct sparse LU (``spsolve``) suffers catastrophic fill-in on random transition graphs
    (49 s at 10^4 states), so above 2000 states GMRES is used: the spectrum of
    ``I - gamma P`` lies in the disc of radius ``gamma`` around 1, where Krylov methods converge
    geometrically. The answer is checked: the residual must be below 1e-10 relative to ``b``.
    """
    n = lhs.shape[0]
    if n <= 2000:
        return spla.spsolve(lhs, b)
    scale = max(1.0, float(np.max(np.abs(b))))
    x, status = spla.gmres(lhs, b, rtol=1e-13, atol=1e-13 * scale, restart=50,
                           maxiter=10_000)
    residual = float(np.max(np.abs(lhs @ x - b)))
    if status != 0 or residual > 1e-9 * scale:
        x = spla.spsolve(lhs, b)  # slow but exact fallback (e.g. gamma = 1 near-singular)
    return x


def _start_values(mdp: MDP, V0) -> np.ndarray:
    if V0 is None:
        return np.zeros(mdp.n_states)
    V = np.array(V0, dtype=float)
    if V.shape != (mdp.n_states,):
        raise ValueError(f"V0 must have shape ({mdp.n_states},); got {V.shape}")
    V[mdp.terminal] = 0.0
    return V


def bellman_expectation(mdp: MDP, policy, V: np.ndarray) -> np.ndarray:
    r"""The Bellman expectation operator :math:`(T^\pi V)(s) = r^\pi(s) + \gamma (P^\pi V)(s)`.

    ``policy`` (S, A) or (S,); ``V`` (S,) -> (S,). A :math:`\gamma`-contraction in sup norm.
    """
    P_pi, r_pi = mdp.policy_matrix(policy)
    out = r_pi + mdp.gamma * (P_pi @ V)
    out[mdp.terminal] = 0.0
    return out


def bellman_optimality(mdp: MDP, V: np.ndarray) -> np.ndarray:
    r"""The Bellman optimality operator, (S,) -> (S,):
    :math:`(T^* V)(x) = \max_a \sum_{x'} P(x' \mid x, a) [r(x, a, x') + \gamma V(x')]`."""
    out = mdp.backup(V).max(axis=1)
    out[mdp.terminal] = 0.0
    return out


def q_from_v(mdp: MDP, V: np.ndarray) -> np.ndarray:
    r"""Action values from state values:
    :math:`Q(s, a) = \sum_{s'} P(s, a, s') [R(s, a, s') + \gamma V(s')]`.

    ``V`` (S,) -> ``Q`` (S, A). Sutton & Barto (2018), equation 4.6.
    """
    V = np.asarray(V, dtype=float)
    if V.shape != (mdp.n_states,):
        raise ValueError(f"V must have shape ({mdp.n_states},); got {V.shape}")
    return mdp.backup(V)


def _argmax_first(Q: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Best actions with ties (within ``tol`` of the row max) resolved to the lowest index;
    also returns the tie mask (S, A)."""
    best = Q.max(axis=1, keepdims=True)
    scale = np.maximum(1.0, np.abs(best))
    ties = Q >= best - tol * scale
    return ties.argmax(axis=1), ties


def greedy_policy(mdp: MDP, V: np.ndarray, *, ties: str = "first", tol: float = 1e-9):
    r"""Policy improvement: :math:`\pi'(s) = \arg\max_a Q(s, a)` with :math:`Q` from ``V``.

    Ties: actions whose value is within ``tol`` (relative, for values above 1) of the best are
    tied. ``ties="first"`` returns a deterministic policy (S,) of ints choosing the lowest tied
    action index; ``ties="uniform"`` returns a stochastic (S, A) policy spreading probability
    evenly over the tied actions (handy to see every optimal action). Terminal states get
    action 0 (or uniform). (``ties`` changes the return type, (S,) ints or (S, A) floats:
    kept because chapter 3 relies on both; every public function accepts both kinds of
    policy.) Sutton & Barto (2018), section 4.2.
    """
    ck.check_kind(ties, ("first", "uniform"), "ties", "greedy_policy")
    Q = q_from_v(mdp, V)
    pi, tie_mask = _argmax_first(Q, tol)
    pi[mdp.terminal] = 0
    if ties == "first":
        return pi.astype(np.intp)
    tie_mask[mdp.terminal] = True
    return tie_mask / tie_mask.sum(axis=1, keepdims=True)


# -------------------------------------------------------------------------------------------
# policy evaluation
# -------------------------------------------------------------------------------------------
def evaluation_sweeps(mdp: MDP, policy, *, V0=None) -> Iterator[np.ndarray]:
    r"""Iterative policy evaluation as a generator of iterates (for figures).

    .. math:: V_{k+1} = r^\pi + \gamma P^\pi V_k, \qquad V_0 = 0

    Yields ``V_1, V_2, ...`` (each a fresh (S,) array) forever; the caller stops.
    Synchronous (Jacobi) sweeps: each iterate is computed from the previous one only.
    """
    P_pi, r_pi = mdp.policy_matrix(policy)
    live = ~mdp.terminal
    V = _start_values(mdp, V0)
    while True:
        V = r_pi + mdp.gamma * (P_pi @ V)
        V[~live] = 0.0
        yield V


def policy_evaluation(
    mdp: MDP,
    policy,
    *,
    method: str = "linear",
    tol: float = 1e-6,
    max_iter: int = 1_000_000,
    V0=None,
    return_info: bool = False,
):
    r"""The value :math:`V^\pi` of a policy.

    ``method="linear"`` solves the Bellman equation exactly as a linear system
    (the SCOOL deck: :math:`(I - A) V = B` with :math:`A = \gamma P^\pi`, :math:`B = r^\pi`):

    .. math:: (I - \gamma P^\pi) V^\pi = r^\pi

    restricted to the non-terminal states (``V = 0`` on terminal ones).

    ``method="iterative"`` sweeps :math:`V_{k+1} = r^\pi + \gamma P^\pi V_k` from ``V0``
    (default 0) until :math:`\|V_{k+1} - V_k\|_\infty < \epsilon (1-\gamma) / (2\gamma)` with
    :math:`\epsilon` = ``tol``.

    Parameters
    ----------
    mdp : MDP
    policy : ndarray (S, A) stochastic, or (S,) ints deterministic
    method : "linear" or "iterative"
    tol : float
        :math:`\epsilon` of the stopping rule (iterative only).
    max_iter : int
        Safety cap on sweeps (iterative only); exceeding it raises ``ValueError``.
    return_info : bool
        Also return a dict with ``n_iter`` and ``deltas`` (iterative): ``(V, info)``. (A
        flag that changes the return type: kept because chapter 2 uses it; new functions
        return a NamedTuple such as :class:`Solution` instead.)

    Returns
    -------
    V : ndarray (S,)

    Sutton & Barto (2018), section 4.1.
    """
    ck.check_mdp(mdp, "policy_evaluation")
    ck.check_kind(method, ("linear", "iterative"), "method", "policy_evaluation")
    S = mdp.n_states
    P_pi, r_pi = mdp.policy_matrix(policy)
    if mdp.gamma == 1:
        check_terminates(mdp, P_pi)
    info: dict[str, Any] = {"method": method}
    if method == "linear":
        live = np.flatnonzero(~mdp.terminal)
        V = np.zeros(S)
        if len(live):
            M = P_pi[live][:, live] if sp.issparse(P_pi) else P_pi[np.ix_(live, live)]
            if sp.issparse(M):
                lhs = sp.identity(len(live), format="csc") - mdp.gamma * sp.csc_array(M)
                V[live] = _sparse_solve(lhs, r_pi[live])
            else:
                V[live] = np.linalg.solve(np.eye(len(live)) - mdp.gamma * M, r_pi[live])
        info["n_iter"] = 0
    else:  # "iterative"
        threshold = stop_threshold(mdp.gamma, tol)
        V = _start_values(mdp, V0)
        deltas = []
        for k, V_new in enumerate(evaluation_sweeps(mdp, policy, V0=V), start=1):
            delta = float(np.max(np.abs(V_new - V))) if S else 0.0
            deltas.append(delta)
            V = V_new
            if delta < threshold:
                break
            if k >= max_iter:
                raise ValueError(
                    f"iterative policy evaluation did not meet its stopping rule in {max_iter} "
                    f"sweeps (last change {delta:.3g}, threshold {threshold:.3g})"
                )
        info.update(n_iter=len(deltas), deltas=deltas, threshold=threshold)
    return (V, info) if return_info else V


# -------------------------------------------------------------------------------------------
# control
# -------------------------------------------------------------------------------------------
def policy_iteration(
    mdp: MDP,
    *,
    policy=None,
    method: str = "linear",
    tol: float = 1e-6,
    max_iter: int = 10_000,
) -> Solution:
    r"""Howard's policy iteration: evaluate, improve, until the policy is stable.

    .. math:: V_k = V^{\pi_k}, \qquad
              \pi_{k+1}(s) = \arg\max_a \sum_{s'} P(s, a, s') [R(s, a, s') + \gamma V_k(s')]

    Improvement keeps the current action when it is tied with the best (so the loop cannot
    cycle between equally good actions); otherwise the lowest tied index wins. Terminates in
    finitely many iterations because each policy is strictly better than the last.

    Parameters
    ----------
    policy : (S,) ints or (S, A), optional
        Initial policy; default: greedy with respect to the immediate reward (``V = 0``).
        A stochastic (S, A) policy is evaluated and improved once to give the first
        deterministic policy. With ``gamma = 1`` it must terminate from every state.
    method : "linear" or "iterative"
        How each policy is evaluated.

    Returns
    -------
    Solution(V, pi, info)
        ``info["policies"]`` and ``info["values"]`` list every iterate, ``info["n_iter"]`` the
        number of improvement steps.

    Sutton & Barto (2018), section 4.3; Howard (1960).
    """
    ck.check_mdp(mdp, "policy_iteration")
    ck.check_positive_int(max_iter, "max_iter", "policy_iteration")
    S, A = mdp.shape
    if policy is None:
        pi = greedy_policy(mdp, np.zeros(S))
    elif np.ndim(policy) == 2:
        # a stochastic start (e.g. the deck's uniform policy): evaluate it, then improve it
        policy = as_policy_matrix(policy, S, A)
        pi = greedy_policy(mdp, policy_evaluation(mdp, policy, method=method, tol=tol))
    else:
        pi = check_deterministic(policy, S, A).copy()
    policies, values = [pi.copy()], []
    for k in range(1, max_iter + 1):
        V = policy_evaluation(mdp, pi, method=method, tol=tol)
        values.append(V)
        Q = q_from_v(mdp, V)
        best, ties = _argmax_first(Q, 1e-9)
        keep = ties[np.arange(S), pi]
        new_pi = np.where(keep, pi, best)
        new_pi[mdp.terminal] = pi[mdp.terminal]
        if np.array_equal(new_pi, pi):
            return Solution(V, pi, {"n_iter": k, "policies": policies, "values": values, "Q": Q})
        pi = new_pi
        policies.append(pi.copy())
    raise ValueError(f"policy iteration did not converge in {max_iter} iterations")


def _sweeps(mdp: MDP, V0=None) -> Iterator[tuple[np.ndarray, float, float]]:
    """Synchronous Bellman optimality sweeps yielding ``(V_{k+1}, lo, hi)`` where ``lo`` and
    ``hi`` are the min and max of ``V_{k+1} - V_k``. Buffers are allocated once."""
    S, A = mdp.shape
    V = _start_values(mdp, V0)
    V_new = np.empty(S)
    Q = np.empty(S * A)
    diff = np.empty(S)
    term = np.flatnonzero(mdp.terminal)
    while True:
        mdp.backup(V, out=Q)
        Q2 = Q.reshape(S, A)
        np.copyto(V_new, Q2[:, 0])
        for a in range(1, A):
            np.maximum(V_new, Q2[:, a], out=V_new)
        V_new[term] = 0.0
        np.subtract(V_new, V, out=diff)
        lo, hi = (float(diff.min()), float(diff.max())) if S else (0.0, 0.0)
        V, V_new = V_new, V
        yield V, lo, hi


def value_iteration_sweeps(mdp: MDP, *, V0=None) -> Iterator[tuple[np.ndarray, float]]:
    r"""Value iteration as a generator: yields ``(V_{k+1}, ||V_{k+1} - V_k||_inf)`` forever.

    .. math:: V_{k+1}(s) = \max_a \sum_{s'} P(s, a, s') [R(s, a, s') + \gamma V_k(s')]

    Synchronous sweeps; the yielded array is reused between steps, copy it to keep it.
    Buffers are allocated once, so a sweep costs one sparse mat-vec plus O(S A) work.
    """
    for V, lo, hi in _sweeps(mdp, V0):
        yield V, max(-lo, hi)


def value_iteration(
    mdp: MDP,
    *,
    tol: float = 1e-6,
    max_iter: int = 1_000_000,
    V0=None,
    keep_history: bool = False,
    stop: str = "sup",
) -> Solution:
    r"""Value iteration with the decks' stopping rule.

    .. math:: V_{k+1}(s) = \max_a \sum_{s'} P(s, a, s') [R(s, a, s') + \gamma V_k(s')]
              \quad \text{until} \quad
              \|V_{k+1} - V_k\|_\infty < \epsilon \frac{1 - \gamma}{2 \gamma}

    with :math:`\epsilon` = ``tol``. Returns ``Solution(V, pi, info)`` where ``pi`` is greedy
    with respect to the final ``V`` (lowest index among ties) and ``info`` holds ``n_iter``,
    ``deltas`` (one per sweep), ``threshold`` and, with ``keep_history=True``, ``history``:
    the list of iterates ``V_1, V_2, ...`` for figures.

    ``stop="span"`` uses the span seminorm instead (the rule of MDPToolbox): stop when
    :math:`\operatorname{sp}(V_{k+1} - V_k) = \max - \min < \epsilon (1-\gamma)/\gamma` and
    return the midpoint of MacQueen's bounds,

    .. math:: V = V_{k+1} + \frac{\gamma}{1 - \gamma} \cdot
              \frac{\max(V_{k+1} - V_k) + \min(V_{k+1} - V_k)}{2},

    which is also within :math:`\epsilon/2` of :math:`V^*` but often needs far fewer sweeps:
    the span shrinks at the chain's mixing rate, the sup norm only like :math:`\gamma^k`
    (MacQueen 1966; Puterman 1994, section 6.6). Needs ``gamma < 1``.

    With ``gamma = 1`` the MDP must be episodic; convergence then needs every policy to
    terminate or the non-terminating ones to be bad (stochastic shortest path conditions,
    Bertsekas & Tsitsiklis 1991); ``max_iter`` guards the loop.

    Sutton & Barto (2018), section 4.4; Puterman (1994), section 6.3.
    """
    ck.check_mdp(mdp, "value_iteration")
    ck.check_kind(stop, ("sup", "span"), "stop", "value_iteration")
    ck.check_positive_int(max_iter, "max_iter", "value_iteration")
    if mdp.gamma == 1 and not mdp.terminal.any():
        raise ValueError("value iteration with gamma = 1 needs an episodic MDP (terminal states)")
    if stop == "span" and mdp.gamma == 1:
        raise ValueError("stop='span' needs gamma < 1 (MacQueen's bounds divide by 1 - gamma)")
    threshold = stop_threshold(mdp.gamma, tol)
    if stop == "span" and mdp.gamma > 0:
        threshold = tol * (1 - mdp.gamma) / mdp.gamma
    deltas: list[float] = []
    history: list[np.ndarray] = []
    V, lo, hi = None, 0.0, 0.0
    for k, (V, lo, hi) in enumerate(_sweeps(mdp, V0), start=1):
        delta = max(-lo, hi)
        deltas.append(delta)
        if keep_history:
            history.append(V.copy())
        if (hi - lo if stop == "span" else delta) < threshold:
            break
        if k >= max_iter:
            raise ValueError(
                f"value iteration did not meet its stopping rule in {max_iter} sweeps (last "
                f"change {delta:.3g}, threshold {threshold:.3g})"
            )
    V = V.copy()
    if stop == "span" and 0 < mdp.gamma < 1:
        V += mdp.gamma / (1 - mdp.gamma) * 0.5 * (hi + lo)
        V[mdp.terminal] = 0.0
    pi = greedy_policy(mdp, V)
    info = {"n_iter": len(deltas), "deltas": deltas, "threshold": threshold, "stop": stop}
    if keep_history:
        info["history"] = history
    return Solution(V, pi, info)


def q_value_iteration(mdp: MDP, *, tol: float = 1e-6, max_iter: int = 1_000_000) -> Solution:
    r"""Value iteration on action values: the Bellman optimality backup for :math:`Q^*`.

    .. math:: Q_{k+1}(x, a) = \sum_{x'} P(x' \mid x, a)
              \bigl[r(x, a, x') + \gamma \max_{a'} Q_k(x', a')\bigr]
              \quad \text{until} \quad
              \|Q_{k+1} - Q_k\|_\infty < \epsilon \frac{1 - \gamma}{2 \gamma}

    from :math:`Q_0 = 0`, with :math:`\max_{a'} Q_k(x', a') = 0` on terminal states. It is the
    full-backup (dynamic programming) counterpart of Q-learning, which replaces the sum over
    :math:`x'` by one sampled transition (chapter 3's table relating DP and TD). Since
    :math:`\max_a Q_k = V_k` of :func:`value_iteration` and
    :math:`\|V_{k+1} - V_k\| \le \|Q_{k+1} - Q_k\| \le \gamma \|V_k - V_{k-1}\|`, it stops at
    the same sweep as value iteration or one sweep later.

    Returns ``Solution(V, pi, info)`` with ``V = max_a Q`` (S,), ``pi`` greedy (lowest index
    among ties) and ``info`` holding ``Q`` (S, A), ``n_iter``, ``deltas`` and ``threshold``.

    Sutton & Barto (2018), equation 4.2 and section 6.5; Watkins (1989).
    """
    ck.check_mdp(mdp, "q_value_iteration")
    ck.check_positive_int(max_iter, "max_iter", "q_value_iteration")
    if mdp.gamma == 1 and not mdp.terminal.any():
        raise ValueError("Q-value iteration with gamma = 1 needs an episodic MDP (terminal states)")
    threshold = stop_threshold(mdp.gamma, tol)
    Q = np.zeros(mdp.shape)
    deltas: list[float] = []
    for _ in range(max_iter):
        V = Q.max(axis=1)
        V[mdp.terminal] = 0.0
        Q_new = mdp.backup(V)
        Q_new[mdp.terminal] = 0.0
        delta = float(np.max(np.abs(Q_new - Q))) if Q.size else 0.0
        deltas.append(delta)
        Q = Q_new
        if delta < threshold:
            break
    else:
        raise ValueError(f"Q-value iteration did not meet its stopping rule in {max_iter} sweeps "
                         f"(last change {deltas[-1]:.3g}, threshold {threshold:.3g})")
    V = Q.max(axis=1)
    V[mdp.terminal] = 0.0
    pi, _ = _argmax_first(Q, 1e-9)
    return Solution(V, pi, {"Q": Q, "n_iter": len(deltas), "deltas": deltas,
                            "threshold": threshold})
