r"""Finite Markov decision processes as arrays.

An MDP is the tuple :math:`(\mathcal{X}, \mathcal{A}, P, r, \gamma)` of the
SCOOL deck, stored as

* ``P`` of shape ``(S, A, S)``: ``P[s, a, s2] = Pr(s2 | s, a)``;
* ``R`` of shape ``(S, A, S)``: the reward of the transition ``s --a--> s2``;
* ``gamma`` in ``[0, 1]``;
* ``terminal``: bool ``(S,)``; a terminal state is absorbing and pays nothing, so that
  solvers can fix ``V = 0`` there and handle ``gamma = 1`` for episodic problems.

The expected reward :math:`r(s, a) = \sum_{s'} P(s' \mid s, a)\, r(s, a, s')` is derived once and
kept as ``mdp.r``.

Large MDPs are stored sparsely: pass ``P`` as a ``scipy.sparse`` matrix of shape ``(S * A, S)``
(row ``s * A + a`` is the distribution of the next state), and ``R`` either as a sparse matrix of
the same shape or as the expected reward ``r`` of shape ``(S, A)`` directly (a dense
``(S, A, S)`` reward would not fit in memory at 10^6 states). Every solver in ``rl101.dp`` works
on both representations through the two operations defined here: :meth:`MDP.backup` (one
Bellman backup of all state-action pairs) and :meth:`MDP.policy_matrix`.

Reference: Sutton & Barto (2018), section 3.1; Puterman (1994), chapter 2.
"""

from __future__ import annotations

import copy
import importlib
from collections.abc import Sequence
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp

from rl101._checks import (
    SUM_TOL,
    as_policy_matrix,
    check_deterministic,
    check_gamma,
    check_positive_int,
    check_prob_vector,
    check_rng,
)

__all__ = ["MDP", "Outcomes", "as_policy_matrix", "from_gymnasium", "random_mdp"]

_ATOL = 1e-8


def _load_csr_matvec():
    """scipy's in-place ``y += A x`` for CSR matrices (what scipy's own ``@`` calls), or
    ``None`` when the private module ``scipy.sparse._sparsetools`` is missing."""
    try:
        _sparsetools = importlib.import_module("scipy.sparse._sparsetools")
    except ImportError:
        return None
    return getattr(_sparsetools, "csr_matvec", None)


#: ``csr_matvec(n_row, n_col, indptr, indices, data, x, y)`` (y += A x, no temporary), or
#: ``None``: :meth:`MDP.backup` then computes ``r + P @ x`` with public scipy only. Private
#: API: if its signature changes, the first call that fails switches to the fallback.
_CSR_MATVEC = _load_csr_matvec()


def _label(labels: Sequence[Any] | None, i: int, kind: str) -> str:
    if labels is None:
        return f"{kind} {i}"
    return f"{kind} {i} ({labels[i]!r})"


def _read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.flags.writeable = False


def _sparse_backup(P, x: np.ndarray, y: np.ndarray) -> None:
    """``y += P @ x`` in place, through scipy's private kernel when it is there."""
    global _CSR_MATVEC
    if _CSR_MATVEC is not None:
        try:
            _CSR_MATVEC(P.shape[0], P.shape[1], P.indptr, P.indices, P.data, x, y)
            return
        except (TypeError, ValueError, AttributeError):
            _CSR_MATVEC = None  # the private API changed: public scipy from now on
    y += P @ x


class Outcomes(NamedTuple):
    r"""The nonzero transitions of an MDP, in CSR order: the table every sampler draws from.

    The outcomes of the pair :math:`(s, a)` (row ``i = s * A + a`` of ``P_flat``) are the
    slice ``indptr[i]:indptr[i + 1]`` of the other arrays, in increasing order of the next
    state. Built once per MDP, lazily (:attr:`MDP.outcomes`); read-only.
    """

    indptr: np.ndarray      #: (S * A + 1,) row starts
    next_state: np.ndarray  #: (nnz,) ints, the next state s' of each outcome
    prob: np.ndarray        #: (nnz,) P(s, a, s') > 0
    reward: np.ndarray      #: (nnz,) R(s, a, s'), or r(s, a) when only r is stored
    cum: np.ndarray         #: (nnz,) within-row cumulative probability, each row's last is 1
    row: np.ndarray         #: (nnz,) ints, the row s * A + a of each outcome


def _outcome_table(mdp: MDP) -> Outcomes:
    S, A = mdp.shape
    P = sp.csr_array(mdp.P_flat, dtype=float, copy=True)  # dense input: zeros dropped
    P.sum_duplicates()
    P.eliminate_zeros()
    P.sort_indices()
    indptr = P.indptr.astype(np.intp)
    nxt = P.indices.astype(np.intp)
    row = np.repeat(np.arange(S * A), np.diff(indptr))
    cum = np.cumsum(P.data)
    before = np.concatenate([[0.0], cum])[indptr[:-1]]  # mass before each row
    row_sum = cum[indptr[1:] - 1] - before
    cum = (cum - before[row]) / row_sum[row]
    cum[indptr[1:] - 1] = 1.0  # exactly 1: a uniform draw in [0, 1) never falls past a row
    if mdp.R is None:
        reward = mdp.r.reshape(-1)[row]
    elif sp.issparse(mdp.R):
        reward = np.asarray(mdp.R[row, nxt], dtype=float).ravel()
    else:
        reward = mdp.R.reshape(S * A, S)[row, nxt]
    out = Outcomes(indptr, nxt, np.array(P.data), np.array(reward, dtype=float), cum, row)
    _read_only(*out)
    return out


# -- the checks of MDP(...) ---------------------------------------------------------------------
def _check_transitions(P) -> tuple[Any, int, int, bool]:
    """``P`` as a private float array (S, A, S) or int32-indexed CSR (S * A, S); its shape."""
    if sp.issparse(P):
        P = sp.csr_array(P, dtype=float, copy=True)
        if P.ndim != 2:
            raise ValueError("a sparse P must be a 2-d matrix of shape (S * A, S)")
        n_rows, n_states = P.shape
        if n_states == 0 or n_rows % n_states != 0:
            raise ValueError(
                f"a sparse P must have shape (S * A, S); got {P.shape}, whose row count "
                "is not a multiple of its column count"
            )
        n_actions = n_rows // n_states
        P.sum_duplicates()
        P.sort_indices()
        if P.nnz < 2**31 and max(P.shape) < 2**31 and P.indices.dtype != np.int32:
            # int32 indices: 20% faster mat-vecs at 10^6 states and less memory
            P = sp.csr_array((P.data, P.indices.astype(np.int32),
                              P.indptr.astype(np.int32)), shape=P.shape)
        sparse = True
    else:
        P = np.array(P, dtype=float)  # a copy: the caller's array may change, ours must not
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise ValueError(f"P must have shape (S, A, S); got {P.shape}")
        n_states, n_actions = P.shape[:2]
        sparse = False
    if n_states == 0 or n_actions == 0:
        raise ValueError("an MDP needs at least one state and one action")
    return P, int(n_states), int(n_actions), sparse


def _check_labels(states, actions, S: int, A: int) -> tuple[list, list]:
    if states is not None and len(states) != S:
        raise ValueError(f"{len(states)} state labels for {S} states")
    if actions is not None and len(actions) != A:
        raise ValueError(f"{len(actions)} action labels for {A} actions")
    return (list(states) if states is not None else list(range(S)),
            list(actions) if actions is not None else list(range(A)))


def _first_negative(P, sparse: bool) -> str:
    if sparse:
        k = int(np.flatnonzero(P.data < 0)[0])
        row = int(np.searchsorted(P.indptr, k, side="right") - 1)
        return f"row {row} (s * A + a), column {int(P.indices[k])}"
    return str(tuple(int(i) for i in np.argwhere(P < 0)[0]))


def _check_probabilities(P, sparse: bool, S: int, A: int, states, actions) -> None:
    """Finite, non-negative, each row ``P[s, a, :]`` summing to one."""
    data = P.data if sparse else P
    if not np.all(np.isfinite(data)):
        raise ValueError("P contains NaN or infinite entries")
    if np.any(data < 0):
        raise ValueError(f"P has a negative probability at {_first_negative(P, sparse)}")
    row_sums = np.asarray(P.sum(axis=1)).reshape(S, A) if sparse else P.sum(axis=2)
    bad = np.argwhere(np.abs(row_sums - 1.0) > SUM_TOL)
    if len(bad):
        s, a = map(int, bad[0])
        raise ValueError(
            f"P[{s}, {a}, :] sums to {row_sums[s, a]:.6g}, not 1 "
            f"({_label(states, s, 'state')}, {_label(actions, a, 'action')}); "
            f"{len(bad)} row(s) in all"
        )


def _check_rewards(R, P, sparse: bool, S: int, A: int) -> tuple[Any, np.ndarray]:
    """``(R or None, r)``: the transition rewards as stored (``None`` when only the expected
    reward ``r`` (S, A) is given) and ``r(s, a) = sum_s2 P R``."""
    if sp.issparse(R):
        R = sp.csr_array(R, dtype=float, copy=True)
        if R.shape != (S * A, S):
            raise ValueError(f"a sparse R must have shape {(S * A, S)}; got {R.shape}")
        if not np.all(np.isfinite(R.data)):
            raise ValueError("R contains NaN or infinite entries")
        P_flat = P if sparse else sp.csr_array(P.reshape(S * A, S))
        return R, np.asarray(P_flat.multiply(R).sum(axis=1)).reshape(S, A)
    R = np.array(R, dtype=float)
    if R.shape not in ((S, A), (S, A, S)):
        raise ValueError(f"R must have shape {(S, A, S)} or {(S, A)}; got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("R contains NaN or infinite entries")
    if R.shape == (S, A):
        return None, R
    if sparse:
        raise ValueError(
            "a sparse MDP takes R as a sparse (S * A, S) matrix or as the expected "
            "reward of shape (S, A), not a dense (S, A, S) array"
        )
    return R, np.einsum("ijk,ijk->ij", P, R)


def _check_terminal(terminal, P, sparse: bool, r: np.ndarray, states: list,
                    actions: list) -> np.ndarray:
    """A bool mask (S,) from a mask or a list of indices; terminal states must be absorbing
    (``P[s, a, s] = 1``) and pay 0 under every action."""
    S, A = r.shape
    if terminal is None:
        return np.zeros(S, dtype=bool)
    terminal = np.asarray(terminal)
    is_mask = terminal.dtype == bool or np.isin(terminal, [0, 1]).all()
    if terminal.shape == (S,) and is_mask:
        terminal = terminal.astype(bool)
    else:  # a list of terminal state indices
        idx = terminal.astype(int).ravel()
        if np.any((idx < 0) | (idx >= S)):
            raise ValueError(f"terminal state indices must lie in 0..{S - 1}")
        terminal = np.zeros(S, dtype=bool)
        terminal[idx] = True
    for s in np.flatnonzero(terminal):
        s = int(s)
        for a in range(A):
            stay = P[[s * A + a], [s]][0] if sparse else P[s, a, s]
            if abs(stay - 1.0) > SUM_TOL:
                raise ValueError(
                    f"terminal {_label(states, s, 'state')} is not absorbing under "
                    f"{_label(actions, a, 'action')}: P[{s}, {a}, {s}] = {stay:.6g}"
                )
            if abs(r[s, a]) > _ATOL:
                raise ValueError(
                    f"terminal {_label(states, s, 'state')} pays reward {r[s, a]:.6g} "
                    f"under {_label(actions, a, 'action')}; terminal states pay 0"
                )
    return terminal


def _check_initial(initial, terminal: np.ndarray) -> np.ndarray:
    """The initial distribution (S,); default uniform over the non-terminal states."""
    S = len(terminal)
    if initial is None:
        live = ~terminal
        initial = live.astype(float) if live.any() else np.ones(S)
        return initial / initial.sum()
    return check_prob_vector(initial, S, "initial").copy()


class MDP:
    r"""A finite MDP, validated at construction.

    Parameters
    ----------
    P : ndarray (S, A, S) or scipy.sparse matrix (S * A, S)
        Transition probabilities, ``P[s, a, s2] = Pr(s2 | s, a)``.
    R : ndarray (S, A, S), scipy.sparse matrix (S * A, S), or ndarray (S, A)
        Reward of each transition; an ``(S, A)`` array is taken as the expected reward
        :math:`r(s, a)` itself (useful for sparse MDPs).
    gamma : float
        Discount factor in ``[0, 1]``.
    terminal : array-like of bool (S,), optional
        Terminal states. They must be absorbing (``P[s, a, s] = 1`` for every ``a``) with zero
        reward.
    states, actions : sequences, optional
        Display labels; states and actions themselves are integers.
    initial : array-like (S,), optional
        Distribution of the initial state (used by environments and Monte Carlo); uniform over
        non-terminal states when omitted.

    An MDP is immutable in effect: it keeps private copies of ``P`` and ``R``, and its arrays
    (``P``, ``R``, ``r``, ``terminal``, ``initial``, :attr:`outcomes`) are read-only, so the
    outcome table cached from them cannot go stale. :meth:`dense_P` and :meth:`dense_R`
    return fresh arrays the caller may change; :meth:`with_gamma` shares the arrays.

    Raises
    ------
    TypeError
        ``gamma`` not a number.
    ValueError
        On any inconsistency, naming the state/action at fault.
    """

    def __init__(
        self,
        P,
        R,
        gamma: float,
        terminal=None,
        states: Sequence[Any] | None = None,
        actions: Sequence[Any] | None = None,
        initial=None,
    ) -> None:
        P, S, A, self.sparse = _check_transitions(P)
        self.n_states, self.n_actions = S, A
        self.states, self.actions = _check_labels(states, actions, S, A)
        _check_probabilities(P, self.sparse, S, A, self.states, self.actions)
        self.R, self.r = _check_rewards(R, P, self.sparse, S, A)
        #: only r(s, a) was given; R(s, a, s2) = r(s, a) is consistent with it
        self.R_is_expected = self.R is None
        self.gamma = check_gamma(gamma)
        self.terminal = _check_terminal(terminal, P, self.sparse, self.r, self.states,
                                        self.actions)
        self.initial = _check_initial(initial, self.terminal)
        self.P = P
        # flat (S * A, S) view used by every backup
        self._P_flat = P if self.sparse else P.reshape(S * A, S)
        self._r_flat = self.r.reshape(S * A)
        for a in (P, self.R):
            if sp.issparse(a):
                _read_only(a.data, a.indices, a.indptr)
            elif a is not None:
                _read_only(a)
        _read_only(self.r, self.terminal, self.initial)

    # ---------------------------------------------------------------------------------------
    @cached_property
    def outcomes(self) -> Outcomes:
        """The outcome table (:class:`Outcomes`) every sampler draws from: the environments
        (:class:`~rl101.envs.TabularEnv`), Monte Carlo (:mod:`rl101.mc`) and sample-based
        evaluation (:mod:`rl101.td`). Built on first use, then cached."""
        return _outcome_table(self)

    @property
    def shape(self) -> tuple[int, int]:
        """``(S, A)``."""
        return self.n_states, self.n_actions

    def __repr__(self) -> str:
        kind = "sparse" if self.sparse else "dense"
        return (
            f"MDP(S={self.n_states}, A={self.n_actions}, gamma={self.gamma}, "
            f"terminal={int(self.terminal.sum())}, {kind})"
        )

    def with_gamma(self, gamma: float) -> MDP:
        """The same MDP (same class, same read-only arrays, same cached :attr:`outcomes`)
        with another discount factor."""
        other = copy.copy(self)
        other.gamma = check_gamma(gamma)
        return other

    @property
    def P_flat(self):
        """Transitions as a ``(S * A, S)`` matrix (a view for dense MDPs)."""
        return self._P_flat

    def dense_P(self) -> np.ndarray:
        """``P`` as a dense ``(S, A, S)`` array (for small MDPs and display); a fresh copy."""
        if self.sparse:
            return self.P.toarray().reshape(self.n_states, self.n_actions, self.n_states)
        return self.P.copy()

    def dense_R(self) -> np.ndarray:
        """``R`` as a dense ``(S, A, S)`` array; ``R(s, a, s2) = r(s, a)`` if only r was given.
        A fresh copy."""
        S, A = self.shape
        if self.R is None:
            return np.repeat(self.r[:, :, None], S, axis=2)
        if sp.issparse(self.R):
            return self.R.toarray().reshape(S, A, S)
        return self.R.copy()

    # -- the two operations every solver is written with -----------------------------------
    def backup(self, V: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        r"""One Bellman backup of every state-action pair.

        .. math:: Q(s, a) = r(s, a) + \gamma \sum_{s'} P(s' \mid s, a) V(s')

        ``V`` has shape ``(S,)``; returns ``Q`` of shape ``(S, A)``. Terminal states keep
        ``Q = 0`` because they are absorbing with zero reward and solvers hold ``V = 0`` there.
        """
        V = np.asarray(V, dtype=float)
        if out is None:
            out = np.empty(self.n_states * self.n_actions)
        flat = out.reshape(-1)
        x = V * self.gamma  # scale the (S,) vector, not the (S * A,) result
        if self.sparse:
            # y = r + P (gamma V), accumulated in place: no temporary of size S * A
            np.copyto(flat, self._r_flat)
            _sparse_backup(self._P_flat, x, flat)
        else:
            np.dot(self._P_flat, x, out=flat)
            flat += self._r_flat
        return out.reshape(self.n_states, self.n_actions)

    def policy_matrix(self, policy) -> tuple[Any, np.ndarray]:
        r"""The Markov chain of a policy: :math:`P^\pi` (S, S) and :math:`r^\pi` (S,).

        .. math:: P^\pi(s, s') = \sum_a \pi(a \mid s) P(s' \mid s, a), \qquad
                  r^\pi(s) = \sum_a \pi(a \mid s) r(s, a)

        ``policy`` is a stochastic ``(S, A)`` array or a deterministic ``(S,)`` array of ints.
        ``P^\pi`` is dense for dense MDPs and ``scipy.sparse`` for sparse ones.
        """
        S, A = self.shape
        if np.ndim(policy) == 1:
            pi = check_deterministic(policy, S, A)
            rows = np.arange(S) * A + pi
            P_pi = self._P_flat[rows]
            r_pi = self._r_flat[rows]
            return P_pi, r_pi
        policy = as_policy_matrix(policy, S, A)
        r_pi = np.einsum("sa,sa->s", policy, self.r)
        if self.sparse:
            # aggregation matrix: row s sums rows s*A .. s*A+A-1 weighted by policy[s]
            G = sp.csr_array(
                (policy.reshape(-1), (np.repeat(np.arange(S), A), np.arange(S * A))),
                shape=(S, S * A),
            )
            return G @ self._P_flat, r_pi
        return np.einsum("sa,sat->st", policy, self.P), r_pi


def from_gymnasium(env, *, gamma: float) -> MDP:
    """Convert a tabular gymnasium environment into an :class:`MDP`.

    Reads ``env.unwrapped.P``, the table ``P[s][a] -> [(prob, s2, reward, terminated), ...]``
    that Gymnasium's toy-text environments (FrozenLake-v1, CliffWalking, Taxi) and rl101's own
    environments expose. Repeated outcomes ``(s2)`` of the same ``(s, a)`` are added up, their
    reward averaged with the probabilities as weights. A state that some transition enters with
    ``terminated=True`` becomes a terminal state of the MDP (absorbing, zero reward) whatever
    the table says happens after it.
    """
    base = getattr(env, "unwrapped", env)
    table = getattr(base, "P", None)
    if not isinstance(table, dict):
        raise TypeError(
            f"{type(base).__name__} has no transition table P[s][a] -> "
            "[(prob, s2, reward, terminated)]; only tabular environments convert to an MDP"
        )
    S = int(base.observation_space.n)
    A = int(base.action_space.n)
    P = np.zeros((S, A, S))
    PR = np.zeros((S, A, S))  # sum of prob * reward, divided by P at the end
    terminal = np.zeros(S, dtype=bool)
    for s in range(S):
        if s not in table:
            raise ValueError(f"the transition table has no entry for state {s}")
        for a in range(A):
            outcomes = table[s].get(a) if isinstance(table[s], dict) else table[s][a]
            if not outcomes:
                raise ValueError(f"the transition table has no outcomes for state {s}, action {a}")
            for prob, s2, reward, done in outcomes:
                P[s, a, s2] += prob
                PR[s, a, s2] += prob * reward
                if done:
                    terminal[s2] = True
    with np.errstate(invalid="ignore", divide="ignore"):
        R = np.where(P > 0, PR / np.where(P > 0, P, 1.0), 0.0)
    for s in np.flatnonzero(terminal):
        P[s] = 0.0
        P[s, :, s] = 1.0
        R[s] = 0.0
    initial = getattr(base, "initial_state_distrib", None)
    if initial is not None:
        initial = np.asarray(initial, dtype=float)
        initial = initial / initial.sum() if initial.shape == (S,) else None
    return MDP(P, R, gamma, terminal=terminal, initial=initial)


def random_mdp(
    n_states: int,
    n_actions: int,
    rng: np.random.Generator,
    *,
    gamma: float = 0.9,
    n_successors: int | None = None,
    n_terminal: int = 0,
    sparse: bool | None = None,
    reward_scale: float = 1.0,
) -> MDP:
    """Draw a random MDP.

    Parameters
    ----------
    n_states, n_actions : int
        ``S`` and ``A``.
    rng : numpy.random.Generator
        The only source of randomness.
    gamma : float
        Discount factor.
    n_successors : int, optional
        Number of possible next states of each ``(s, a)`` (drawn with replacement, so possibly
        fewer distinct ones); ``None`` means every state (a dense MDP).
    n_terminal : int
        The last ``n_terminal`` states are made terminal. Every non-terminal ``(s, a)`` then
        also reaches a terminal state with positive probability, so every policy terminates and
        ``gamma = 1`` is allowed.
    sparse : bool, optional
        Store ``P`` as ``scipy.sparse`` (default: when ``n_successors`` is given and
        ``S > 2000``). A sparse MDP takes its reward as ``r(s, a)``.
    reward_scale : float
        Rewards are drawn uniformly in ``[-reward_scale, reward_scale]``.
    """
    S = check_positive_int(n_states, "n_states", "random_mdp")
    A = check_positive_int(n_actions, "n_actions", "random_mdp")
    check_rng(rng, "random_mdp")
    if not 0 <= n_terminal < S:
        raise ValueError("n_terminal must lie in [0, n_states)")
    if sparse is None:
        sparse = n_successors is not None and S > 2000
    n_live = S - n_terminal
    if n_successors is None:
        if sparse:
            raise ValueError("a sparse random MDP needs n_successors")
        w = rng.exponential(size=(S, A, S))
        if n_terminal:
            w[:, :, n_live:] += 0.05 * w.sum(axis=2, keepdims=True) / n_terminal
        P = w / w.sum(axis=2, keepdims=True)
        R = rng.uniform(-reward_scale, reward_scale, size=(S, A, S))
        terminal = np.zeros(S, dtype=bool)
        terminal[n_live:] = True
        P[terminal] = 0.0
        for s in np.flatnonzero(terminal):
            P[s, :, s] = 1.0
        R[terminal] = 0.0
        return MDP(P, R, gamma, terminal=terminal)

    k = check_positive_int(n_successors, "n_successors", "random_mdp")
    rows = S * A
    cols = rng.integers(0, S, size=(rows, k))
    w = rng.random((rows, k)) + 1e-3
    if n_terminal:
        cols[:, -1] = rng.integers(n_live, S, size=rows)  # always a way out
    cols[n_live * A:] = np.repeat(np.arange(n_live, S), A)[:, None]  # terminal self-loops
    w /= w.sum(axis=1, keepdims=True)
    P = sp.csr_array(
        (w.ravel(), (np.repeat(np.arange(rows), k), cols.ravel())), shape=(rows, S)
    )
    r = rng.uniform(-reward_scale, reward_scale, size=(S, A))
    r[n_live:] = 0.0
    terminal = np.zeros(S, dtype=bool)
    terminal[n_live:] = True
    if not sparse:
        return MDP(P.toarray().reshape(S, A, S), r, gamma, terminal=terminal)
    return MDP(P, r, gamma, terminal=terminal)
