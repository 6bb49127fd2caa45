r"""Solving an MDP by linear programming, primal and dual.

The optimal values :math:`V^*` are the smallest :math:`V` that satisfy every Bellman inequality
:math:`V \ge T^* V`, which is a linear program (the SCOOL deck, after Puterman 1994, section
6.9). Its dual reads as a flow problem over discounted state-action occupation measures
:math:`\xi(x, a)`, whose support is an optimal policy.

Both programs are built with PuLP from the nonzero entries of the ``(S * A, S)`` transition
matrix (so sparse MDPs stay sparse) and solved with the CBC solver that PuLP ships.

Terminal states hold ``V = 0``: they get no variable and no constraint, which is what makes
``gamma = 1`` work for episodic MDPs.

References: Puterman (1994), *Markov Decision Processes*, section 6.9; de Farias & Van Roy
(2003), "The linear programming approach to approximate dynamic programming", *Operations
Research* 51(6); the SCOOL deck (the LP formulation of the Bellman equation).
"""

from __future__ import annotations

import itertools
import time
import warnings
from typing import Any

import numpy as np
import pulp
import scipy.sparse as sp

from rl101.dp import Solution, greedy_policy, policy_evaluation
from rl101.mdp import MDP

__all__ = ["solve_lp", "trap_states"]


def _default_solver() -> pulp.LpSolver:
    # PuLP 3.3 marks its bundled CBC (PULP_CBC_CMD) as deprecated for PuLP 4.0; the bundled
    # binary is what makes `pip install pulp` enough, so we keep it and silence the notice.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return pulp.PULP_CBC_CMD(msg=False)


def _variable(prob: pulp.LpProblem, name: str, low: float | None = None,
              up: float | None = None) -> pulp.LpVariable:
    """A continuous variable of ``prob`` (PuLP >= 3.3 owns variables by the model)."""
    if hasattr(prob, "add_variable"):
        return prob.add_variable(name, lowBound=low, upBound=up)
    return pulp.LpVariable(name, lowBound=low, upBound=up)


def trap_states(mdp: MDP) -> tuple[np.ndarray, np.ndarray]:
    """States from which some policy can avoid every terminal state forever.

    Returns ``(trap, stay)``: ``trap`` bool (S,) is the largest set of non-terminal states in
    which every state has an action whose possible next states all lie in the set, and
    ``stay`` bool (S, A) marks those actions (``stay[s, a]``: from ``s``, action ``a`` surely
    stays in ``trap``). Every policy terminates with probability one from every state exactly
    when ``trap`` is empty. Computed by pruning, one sparse mat-vec per round.
    """
    S, A = mdp.shape
    support = sp.csr_array(mdp.P_flat, dtype=float, copy=True)  # dense input: zeros dropped
    support.data = (support.data > 0).astype(float)
    trap = ~mdp.terminal
    while True:
        leaves = (support @ (~trap).astype(float)).reshape(S, A) > 0
        stay = ~leaves & trap[:, None]
        new_trap = stay.any(axis=1)
        if np.array_equal(new_trap, trap):
            return trap, stay
        trap = new_trap


def _check_episodic(mdp: MDP) -> None:
    """For ``gamma = 1``: raise unless the LP's optimum is guaranteed to be ``V*``.

    The LP picks the smallest solution of ``V >= T V``. With ``gamma = 1`` that is ``V*`` when
    every policy that can avoid termination forever loses reward on every such step
    (stochastic-shortest-path conditions, Bertsekas & Tsitsiklis 1991). A loop that pays
    ``r >= 0`` breaks them: the LP becomes unbounded, or its optimum undercuts ``V*``.
    """
    if not mdp.terminal.any():
        raise ValueError(
            "gamma = 1 needs an episodic MDP: this one has no terminal state, so returns do not "
            "converge and the LP has no finite optimum; use gamma < 1 or mark the terminal states"
        )
    _, stay = trap_states(mdp)
    bad = stay & (mdp.r >= 0)
    if bad.any():
        s, a = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"with gamma = 1, from state {s} ({mdp.states[s]!r}) action {a} "
            f"({mdp.actions[a]!r}) can keep the process away from every terminal state forever "
            f"while paying r = {mdp.r[s, a]:.6g} >= 0, so not every policy terminates and the "
            "LP does not determine V*; use gamma < 1 or make such loops cost reward"
        )


def _weights(mdp: MDP, weights) -> np.ndarray:
    if weights is None:
        return np.ones(mdp.n_states)
    w = np.asarray(weights, dtype=float)
    if w.shape != (mdp.n_states,):
        raise ValueError(f"weights must have shape ({mdp.n_states},); got {w.shape}")
    live = ~mdp.terminal
    if not np.all(np.isfinite(w)) or np.any(w[live] <= 0):
        raise ValueError("weights must be finite and positive on every non-terminal state")
    return w


def _bellman_rows(mdp: MDP) -> tuple[np.ndarray, np.ndarray, sp.csr_array]:
    r"""The constraint matrix of the Bellman inequalities on non-terminal states.

    Returns ``live`` (n,) indices of non-terminal states, ``rows`` (m,) indices ``s * A + a`` of
    their state-action pairs, and ``M`` (m, n) sparse with
    :math:`M[(x, a), y] = \mathbb{1}[x = y] - \gamma P(x, a, y)`, so that
    :math:`(M V)(x, a) = V(x) - \gamma \sum_y P(x, a, y) V(y)` (terminal ``y`` contribute 0).
    """
    A = mdp.n_actions
    live = np.flatnonzero(~mdp.terminal)
    rows = (live[:, None] * A + np.arange(A)).ravel()
    P = sp.csr_array(mdp.P_flat[rows])  # dense MDPs: drops the zeros here
    P = sp.csr_array(P[:, live])
    own = sp.csr_array(
        (np.ones(len(rows)), (np.arange(len(rows)), np.repeat(np.arange(len(live)), A))),
        shape=(len(rows), len(live)),
    )
    M = sp.csr_array(own - mdp.gamma * P)
    M.sum_duplicates()
    M.eliminate_zeros()
    return live, rows, M


def _expressions(M: sp.csr_array, variables: list) -> list[pulp.LpAffineExpression]:
    """One ``LpAffineExpression`` per row of the sparse matrix ``M`` over ``variables``."""
    idx, data, ptr = M.indices.tolist(), M.data.tolist(), M.indptr.tolist()
    return [
        pulp.LpAffineExpression(
            [(variables[j], c) for j, c in zip(idx[b:e], data[b:e], strict=True)]
        )
        for b, e in itertools.pairwise(ptr)
    ]


def _check_status(prob: pulp.LpProblem, which: str) -> str:
    status = pulp.LpStatus[prob.status]
    if status != "Optimal":
        raise ValueError(
            f"the {which} LP was not solved to optimality: the solver reports {status!r}. "
            "For gamma < 1 both programs always have an optimum, so check the solver; for "
            "gamma = 1, check that every policy reaches a terminal state"
        )
    return status


def solve_lp(
    mdp: MDP,
    *,
    dual: bool = False,
    solver: pulp.LpSolver | None = None,
    weights=None,
) -> Solution:
    r"""Solve an MDP with a linear program: the primal over values or the dual over occupations.

    **Primal** (``dual=False``), one variable per non-terminal state, one constraint per
    non-terminal state-action pair (:math:`\mathcal{X}^+` the non-terminal states,
    :math:`V = 0` on terminal ones, :math:`w = 1` by default as in the SCOOL deck):

    .. math::

        \min_V \; \sum_{x \in \mathcal{X}^+} w(x) V(x) \quad \text{s.t.} \quad
        V(x) - \sum_{x'} P(x, a, x') \bigl(R(x, a, x') + \gamma V(x')\bigr) \ge 0
        \quad \forall x \in \mathcal{X}^+, a \in \mathcal{A}.

    ``V`` is the LP solution (CBC reports it to about 8 significant digits); ``pi`` is greedy
    with respect to it (``rl101.dp.greedy_policy``, lowest index among ties). For
    ``gamma < 1`` the variables get the box :math:`|V(x)| \le 1 + \max|r| / (1 - \gamma)`,
    which never binds (so it changes neither the optimum nor the shadow prices) but makes
    CBC's simplex several times faster than on free variables.

    **Dual** (``dual=True``), one variable per non-terminal state-action pair, one constraint
    per non-terminal state:

    .. math::

        \max_{\xi \ge 0} \; \sum_{x \in \mathcal{X}^+, a} r(x, a)\, \xi(x, a) \quad \text{s.t.}
        \quad \sum_a \xi(x', a) - \gamma \sum_{x \in \mathcal{X}^+, a} P(x, a, x')\, \xi(x, a)
        = w(x') \quad \forall x' \in \mathcal{X}^+.

    :math:`\xi(x, a) = \sum_{x_0} w(x_0) \sum_t \gamma^t \Pr(x_t = x, a_t = a \mid x_0)` is the
    discounted occupation measure of a policy started from every state with weight
    :math:`w`. Because every weight is positive, every state has
    :math:`\sum_a \xi(x, a) \ge w(x) > 0`, and a basic optimal solution puts its mass on one
    action per state: ``pi[x] = argmax_a xi[x, a]`` (a state whose row is numerically zero
    falls back to the action that is greedy for the constraints' shadow prices, which are the
    dual's view of ``V``). ``V`` is then the exact value of ``pi`` (a linear solve,
    ``rl101.dp.policy_evaluation``), so it is as accurate as the policy is optimal.

    The deck writes the dual constraint as ":math:`\le 1`". That inequality is the dual of the
    primal above (weights 1 per state) *with the extra bound* :math:`V \ge 0`; it gives the same
    optimum whenever :math:`V^* \ge 0` (non-negative rewards, as in the deck's examples). With
    free :math:`V`, the equality used here is the exact dual and works for rewards of any sign.

    With ``gamma = 1`` (episodic MDPs) the occupation measure is bounded only when every policy
    terminates; here every loop that can avoid termination forever must pay a negative reward
    (stochastic-shortest-path conditions), otherwise a ``ValueError`` names the offending
    state and action.

    Parameters
    ----------
    mdp : MDP
        Dense or sparse; the LP is built from the nonzero entries of ``mdp.P_flat`` and
        ``mdp.r``.
    dual : bool
        Solve the dual program instead of the primal.
    solver : pulp.LpSolver, optional
        Default: PuLP's bundled CBC, ``pulp.PULP_CBC_CMD(msg=False)``.
    weights : array-like (S,), optional
        State weights :math:`w > 0` of the primal objective (the dual's right-hand side);
        default 1 for every state. Any positive weights give the same ``V*``.

    Returns
    -------
    Solution(V, pi, info)
        ``V`` (S,) float, ``pi`` (S,) int, ``info`` a dict with ``status`` (``"Optimal"``),
        ``objective`` (float), ``xi`` (S, A) the occupation measure (for the primal, the
        constraints' shadow prices; NaN if the solver gives none; zero rows for terminal
        states), ``prices`` (S,) for the dual, the constraints' shadow prices (its view of
        ``V``), ``n_variables``, ``n_constraints``, ``build_time`` and ``solve_time`` (s).

    Raises
    ------
    TypeError
        ``mdp`` is not an :class:`rl101.mdp.MDP`.
    ValueError
        ``gamma = 1`` without termination guarantees, bad ``weights``, or a solver status
        other than ``"Optimal"`` (named in the message).

    References: Puterman (1994), section 6.9; de Farias & Van Roy (2003); the SCOOL deck.
    """
    if not isinstance(mdp, MDP):
        raise TypeError(f"solve_lp expects an rl101.mdp.MDP; got {type(mdp).__name__}")
    if mdp.gamma == 1:
        _check_episodic(mdp)
    w = _weights(mdp, weights)
    S, A = mdp.shape
    t0 = time.perf_counter()
    live, rows, M = _bellman_rows(mdp)
    r = mdp.r.reshape(-1)[rows].tolist()
    info: dict[str, Any] = {"dual": dual}
    xi = np.zeros((S, A))

    if len(live) == 0:  # every state terminal: nothing to optimise
        info.update(status="Optimal", objective=0.0, xi=xi, n_variables=0, n_constraints=0)
        return Solution(np.zeros(S), np.zeros(S, dtype=np.intp), info)

    if not dual:
        prob = pulp.LpProblem("mdp_primal", pulp.LpMinimize)
        # |V*| <= max |r| / (1 - gamma): for gamma < 1 these bounds never bind, and CBC's
        # simplex runs several times faster on boxed variables than on free ones
        low = up = None
        if mdp.gamma < 1:
            up = 1.0 + float(np.abs(mdp.r).max()) / (1.0 - mdp.gamma)
            low = -up
        V_vars = [_variable(prob, f"V_{x}", low, up) for x in live]
        prob.setObjective(pulp.LpAffineExpression(list(zip(V_vars, w[live].tolist(), strict=True))))
        constraints = []
        for i, expr in enumerate(_expressions(M, V_vars)):
            x, a = divmod(int(rows[i]), A)
            c = pulp.LpConstraint(expr, sense=pulp.LpConstraintGE, rhs=r[i], name=f"Q_{x}_{a}")
            prob.addConstraint(c)
            constraints.append(c)
    else:
        prob = pulp.LpProblem("mdp_dual", pulp.LpMaximize)
        xi_vars = [_variable(prob, f"xi_{q // A}_{q % A}", 0.0) for q in rows.tolist()]
        prob.setObjective(pulp.LpAffineExpression(list(zip(xi_vars, r, strict=True))))
        constraints = []
        for j, expr in enumerate(_expressions(sp.csr_array(M.T), xi_vars)):
            x = int(live[j])
            c = pulp.LpConstraint(
                expr, sense=pulp.LpConstraintEQ, rhs=float(w[x]), name=f"flow_{x}"
            )
            prob.addConstraint(c)
            constraints.append(c)
    t1 = time.perf_counter()
    prob.solve(solver if solver is not None else _default_solver())
    t2 = time.perf_counter()
    which = "dual" if dual else "primal"
    info.update(
        status=_check_status(prob, which),
        objective=float(pulp.value(prob.objective)),
        n_variables=len(prob.variables()),
        n_constraints=len(constraints),
        build_time=t1 - t0,
        solve_time=t2 - t1,
    )
    prices = np.array([np.nan if c.pi is None else c.pi for c in constraints], dtype=float)

    if not dual:
        V = np.zeros(S)
        V[live] = [v.varValue for v in V_vars]
        xi.reshape(-1)[rows] = prices
        info["xi"] = xi
        return Solution(V, greedy_policy(mdp, V), info)

    xi.reshape(-1)[rows] = [v.varValue for v in xi_vars]
    V_prices = np.zeros(S)
    V_prices[live] = prices
    info["xi"] = xi
    info["prices"] = V_prices
    pi = xi.argmax(axis=1).astype(np.intp)
    empty = (xi.sum(axis=1) <= 1e-9 * max(1.0, float(w.max()))) & ~mdp.terminal
    if empty.any() and np.all(np.isfinite(V_prices)):
        pi[empty] = greedy_policy(mdp, V_prices)[empty]
    pi[mdp.terminal] = 0
    V = policy_evaluation(mdp, pi, method="linear")
    return Solution(V, pi, info)
