r"""Finite Markov decision processes as arrays.

An MDP is the tuple :math:`(\mathcal{X}, \mathcal{A}, \mathcal{P}, \mathcal{R}, \gamma)` of the
first lecture deck, stored as

* ``P`` of shape ``(S, A, S)``: ``P[s, a, s2] = Pr(s2 | s, a)``;
* ``R`` of shape ``(S, A, S)``: the reward of the transition ``s --a--> s2``;
* ``gamma`` in ``[0, 1]``;
* ``terminal``: bool ``(S,)``; a terminal state is absorbing and pays nothing, so that
  solvers can fix ``V = 0`` there and handle ``gamma = 1`` for episodic problems.

The expected reward :math:`r(s, a) = \sum_{s'} P(s, a, s') R(s, a, s')` is derived once and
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

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse import _sparsetools  # in-place y += A x (used by scipy's own @)

__all__ = ["MDP", "from_gymnasium", "random_mdp", "as_policy_matrix"]

_ATOL = 1e-8


def _label(labels: Sequence[Any] | None, i: int, kind: str) -> str:
    if labels is None:
        return f"{kind} {i}"
    return f"{kind} {i} ({labels[i]!r})"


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

    Raises
    ------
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
        self.sparse = sp.issparse(P)
        if self.sparse:
            P = sp.csr_array(P, dtype=float)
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
        else:
            P = np.asarray(P, dtype=float)
            if P.ndim != 3 or P.shape[0] != P.shape[2]:
                raise ValueError(f"P must have shape (S, A, S); got {P.shape}")
            n_states, n_actions = P.shape[:2]
        if n_states == 0 or n_actions == 0:
            raise ValueError("an MDP needs at least one state and one action")
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        S, A = self.n_states, self.n_actions

        # -- probabilities -------------------------------------------------------------------
        data = P.data if self.sparse else P
        if not np.all(np.isfinite(data)):
            raise ValueError("P contains NaN or infinite entries")
        if np.any(data < 0):
            idx = self._first_bad(P, P < 0 if not self.sparse else None)
            raise ValueError(f"P has a negative probability at {idx}")
        row_sums = np.asarray(P.sum(axis=1)).reshape(S, A) if self.sparse else P.sum(axis=2)
        bad = np.argwhere(np.abs(row_sums - 1.0) > 1e-6)
        if len(bad):
            s, a = map(int, bad[0])
            raise ValueError(
                f"P[{s}, {a}, :] sums to {row_sums[s, a]:.6g}, not 1 "
                f"({_label(states, s, 'state')}, {_label(actions, a, 'action')}); "
                f"{len(bad)} row(s) in all"
            )
        self.P = P

        # -- rewards -------------------------------------------------------------------------
        self.R = None
        if sp.issparse(R):
            R = sp.csr_array(R, dtype=float)
            if R.shape != (S * A, S):
                raise ValueError(f"a sparse R must have shape {(S * A, S)}; got {R.shape}")
            if not np.all(np.isfinite(R.data)):
                raise ValueError("R contains NaN or infinite entries")
            P_flat = P if self.sparse else sp.csr_array(P.reshape(S * A, S))
            r = np.asarray(P_flat.multiply(R).sum(axis=1)).reshape(S, A)
            self.R = R
        else:
            R = np.asarray(R, dtype=float)
            if R.shape == (S, A):
                r = R.copy()
            elif R.shape == (S, A, S):
                if self.sparse:
                    raise ValueError(
                        "a sparse MDP takes R as a sparse (S * A, S) matrix or as the expected "
                        "reward of shape (S, A), not a dense (S, A, S) array"
                    )
                r = np.einsum("ijk,ijk->ij", P, R)
                self.R = R
            else:
                raise ValueError(f"R must have shape {(S, A, S)} or {(S, A)}; got {R.shape}")
            if not np.all(np.isfinite(R)):
                raise ValueError("R contains NaN or infinite entries")
        self.r = r
        if self.R is None:  # only r(s, a) given: R(s, a, s2) = r(s, a) is consistent with it
            self.R_is_expected = True
        else:
            self.R_is_expected = False

        # -- discount ------------------------------------------------------------------------
        try:
            gamma = float(gamma)
        except (TypeError, ValueError):
            raise ValueError(f"gamma must be a number in [0, 1]; got {gamma!r}") from None
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1]; got {gamma}")
        self.gamma = gamma

        # -- labels --------------------------------------------------------------------------
        if states is not None and len(states) != S:
            raise ValueError(f"{len(states)} state labels for {S} states")
        if actions is not None and len(actions) != A:
            raise ValueError(f"{len(actions)} action labels for {A} actions")
        self.states = list(states) if states is not None else list(range(S))
        self.actions = list(actions) if actions is not None else list(range(A))

        # -- terminal states -----------------------------------------------------------------
        if terminal is None:
            terminal = np.zeros(S, dtype=bool)
        else:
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
                stay = P[[s * A + a], [s]][0] if self.sparse else P[s, a, s]
                if abs(stay - 1.0) > 1e-6:
                    raise ValueError(
                        f"terminal {_label(self.states, s, 'state')} is not absorbing under "
                        f"{_label(self.actions, a, 'action')}: P[{s}, {a}, {s}] = {stay:.6g}"
                    )
                if abs(r[s, a]) > _ATOL:
                    raise ValueError(
                        f"terminal {_label(self.states, s, 'state')} pays reward {r[s, a]:.6g} "
                        f"under {_label(self.actions, a, 'action')}; terminal states pay 0"
                    )
        self.terminal = terminal

        # -- initial distribution ------------------------------------------------------------
        if initial is None:
            initial = (~terminal).astype(float) if (~terminal).any() else np.ones(S)
            initial = initial / initial.sum()
        else:
            initial = np.asarray(initial, dtype=float)
            if initial.shape != (S,) or np.any(initial < 0) or abs(initial.sum() - 1) > 1e-6:
                raise ValueError(f"initial must be a probability vector of shape ({S},)")
        self.initial = initial

        # flat (S * A, S) view used by every backup
        self._P_flat = P if self.sparse else P.reshape(S * A, S)
        self._r_flat = r.reshape(S * A)

    # ---------------------------------------------------------------------------------------
    @staticmethod
    def _first_bad(P, mask):
        if mask is None:  # sparse
            k = int(np.flatnonzero(P.data < 0)[0])
            row = int(np.searchsorted(P.indptr, k, side="right") - 1)
            return f"row {row} (s * A + a), column {int(P.indices[k])}"
        return tuple(int(i) for i in np.argwhere(mask)[0])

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
        """The same MDP with another discount factor."""
        return MDP(
            self.P,
            self.R if self.R is not None else self.r,
            gamma,
            terminal=self.terminal,
            states=self.states,
            actions=self.actions,
            initial=self.initial,
        )

    @property
    def P_flat(self):
        """Transitions as a ``(S * A, S)`` matrix (a view for dense MDPs)."""
        return self._P_flat

    def dense_P(self) -> np.ndarray:
        """``P`` as a dense ``(S, A, S)`` array (for small MDPs and display)."""
        if self.sparse:
            return self.P.toarray().reshape(self.n_states, self.n_actions, self.n_states)
        return self.P

    def dense_R(self) -> np.ndarray:
        """``R`` as a dense ``(S, A, S)`` array; ``R(s, a, s2) = r(s, a)`` if only r was given."""
        S, A = self.shape
        if self.R is None:
            return np.repeat(self.r[:, :, None], S, axis=2)
        if sp.issparse(self.R):
            return self.R.toarray().reshape(S, A, S)
        return self.R

    # -- the two operations every solver is written with -----------------------------------
    def backup(self, V: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        r"""One Bellman backup of every state-action pair.

        .. math:: Q(s, a) = r(s, a) + \gamma \sum_{s'} P(s, a, s') V(s')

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
            P = self._P_flat
            _sparsetools.csr_matvec(
                P.shape[0], P.shape[1], P.indptr, P.indices, P.data, x, flat
            )
        else:
            np.dot(self._P_flat, x, out=flat)
            flat += self._r_flat
        return out.reshape(self.n_states, self.n_actions)

    def policy_matrix(self, policy) -> tuple[Any, np.ndarray]:
        r"""The Markov chain of a policy: :math:`P^\pi` (S, S) and :math:`r^\pi` (S,).

        .. math:: P^\pi(s, s') = \sum_a \pi(s, a) P(s, a, s'), \qquad
                  r^\pi(s) = \sum_a \pi(s, a) r(s, a)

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


def check_deterministic(pi, S: int, A: int) -> np.ndarray:
    """Validate a deterministic policy ``pi`` (S,) of action indices; return it as ints."""
    arr = np.asarray(pi)
    if arr.shape != (S,):
        raise ValueError(f"a deterministic policy must have shape ({S},); got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(arr == np.round(arr)):
            arr = arr.astype(int)
        else:
            raise ValueError("a deterministic policy holds action indices (ints)")
    if np.any((arr < 0) | (arr >= A)):
        s = int(np.flatnonzero((arr < 0) | (arr >= A))[0])
        raise ValueError(f"policy picks action {arr[s]} in state {s}; actions are 0..{A - 1}")
    return arr.astype(np.intp)


def as_policy_matrix(policy, S: int, A: int) -> np.ndarray:
    """Return ``policy`` as a stochastic ``(S, A)`` matrix, validating it.

    A deterministic ``(S,)`` policy of ints becomes its one-hot matrix.
    """
    arr = np.asarray(policy)
    if arr.ndim == 1:
        pi = check_deterministic(arr, S, A)
        out = np.zeros((S, A))
        out[np.arange(S), pi] = 1.0
        return out
    arr = np.asarray(arr, dtype=float)
    if arr.shape != (S, A):
        raise ValueError(
            f"a stochastic policy must have shape ({S}, {A}); got {arr.shape} "
            f"(a deterministic one has shape ({S},))"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        s = int(np.argwhere(~np.isfinite(arr) | (arr < 0))[0][0])
        raise ValueError(f"policy row {s} has a negative or non-finite probability")
    sums = arr.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1) > 1e-6)
    if len(bad):
        raise ValueError(f"policy row {int(bad[0])} sums to {sums[bad[0]]:.6g}, not 1")
    return arr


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
        raise ValueError(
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
    S, A = int(n_states), int(n_actions)
    if S < 1 or A < 1:
        raise ValueError("n_states and n_actions must be positive")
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

    k = int(n_successors)
    if k < 1:
        raise ValueError("n_successors must be positive")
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
