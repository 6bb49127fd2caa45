r"""Value-function approximation: features, semi-gradient TD and SARSA, LSTD, approximate and
fitted Q-iteration, and the deadly triad.

When the state space is too large for a table (the RL 101 deck's 7-DoF arm, Go, chess) the
value is a function with parameters, :math:`\hat v(s, \mathbf{w}) = \mathbf{w}^\top
\mathbf{x}(s)` for *linear* features :math:`\mathbf{x}(s) \in \mathbb{R}^d`.

* **Feature maps** (callables ``x = phi(states) -> (..., d)``): :class:`OneHot` (a table is the
  special case), :class:`StateAggregation`, :class:`RBF`, and :class:`TileCoder` (vectorised,
  exactly one active tile per tiling, asymmetric offsets, optional hashing).
* **Prediction** from recorded :class:`Transitions`: :func:`gradient_mc`,
  :func:`semi_gradient_td0` (and its single update :func:`semi_gradient_td0_update`),
  :func:`n_step_semi_gradient_td` (and :func:`n_step_semi_gradient_td_runs`, many runs and
  step sizes at once), :func:`lstd`; their common limit, the projected Bellman fixed point,
  in expectation: :func:`td_fixed_point`, :func:`expected_td_iterates`, :func:`project`,
  :func:`on_policy_distribution`.
* **Control**: :func:`semi_gradient_sarsa` (any Gymnasium env, tile-coded),
  :func:`mountain_car_sarsa` (Sutton & Barto's figures 10.1-10.2, many runs at once).
* **Batch (offline) control**: :func:`approximate_q_iteration` (the RL 101 deck's approximate
  Q-iteration with its projection step; ``alpha = 1`` is least-squares Q-iteration,
  :func:`least_squares_q_iteration`), :func:`fitted_q_iteration` (extra-trees, Ernst et al.
  2005); :func:`mdp_transitions` turns a known MDP into a weighted batch.
* **Off-policy divergence**: :func:`off_policy_td` (semi-gradient, diverges on Baird's
  counterexample, :func:`rl101.envs.approx.baird`) and :func:`tdc` (gradient-TD, does not).

Randomness only through ``rng`` (a ``numpy.random.Generator``).

References: Sutton & Barto (2018), chapters 9-11; Bradtke & Barto (1996) (LSTD); Tsitsiklis &
Van Roy (1997) (the TD fixed point); Ernst, Geurts & Wehenkel (2005) (fitted Q-iteration);
Riedmiller (2005) (NFQ); Busoniu et al. (2010) (least-squares approximate Q-iteration, the
the RL 101 deck); Baird (1995); Sutton et al. (2009) (TDC).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import numpy as np

from rl101 import _checks
from rl101 import _modelfree as mf
from rl101._units import OneHot, returns_to_go
from rl101.mdp import MDP, as_policy_matrix

__all__ = [
    "RBF",
    "FittedQ",
    "MountainCarRuns",
    "OneHot",
    "QIteration",
    "StateAggregation",
    "TileCoder",
    "Transitions",
    "approximate_q_iteration",
    "expected_td_iterates",
    "fitted_q_iteration",
    "from_episodes",
    "gradient_mc",
    "least_squares_q_iteration",
    "lstd",
    "mdp_transitions",
    "mountain_car_sarsa",
    "n_step_semi_gradient_td",
    "n_step_semi_gradient_td_runs",
    "off_policy_td",
    "on_policy_distribution",
    "project",
    "semi_gradient_sarsa",
    "semi_gradient_td0",
    "semi_gradient_td0_update",
    "td_fixed_point",
    "tdc",
]


# -------------------------------------------------------------------------------------------
# argument checks (the shared ones live in rl101._checks)
# -------------------------------------------------------------------------------------------
def _check_step(alpha, name: str = "alpha") -> float:
    """A step size: a number >= 0 (semi-gradient step sizes may exceed 1 per feature)."""
    if isinstance(alpha, bool):
        raise ValueError(f"{name} must be a number >= 0; got {alpha!r}")
    try:
        v = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number >= 0; got {alpha!r}") from None
    if not (v >= 0 and np.isfinite(v)):
        raise ValueError(f"{name} must be a finite number >= 0; got {alpha!r}")
    return v


def _as_weights(w, d: int, name: str = "w") -> np.ndarray:
    w = np.array(w, dtype=float)
    if w.shape != (d,):
        raise ValueError(f"{name} must have shape ({d},); got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    return w


# -------------------------------------------------------------------------------------------
# feature maps
# -------------------------------------------------------------------------------------------
class StateAggregation:
    r"""Group integer (or real) states into ``n_groups`` equal intervals of ``[low, high)``.

    :math:`x_g(s) = 1` if :math:`s` falls in group :math:`g`, else 0; states outside
    ``[low, high)`` (terminal ends) have no active feature, so :math:`\hat v = 0` there. The
    1000-state walk of Sutton & Barto's figure 9.1 uses ``StateAggregation(1, 1001, 10)``:
    groups of 100 states. ``(...)`` -> ``(..., n_groups)``.
    """

    def __init__(self, low: float, high: float, n_groups: int) -> None:
        self.low, self.high = float(low), float(high)
        if not self.high > self.low:
            raise ValueError(f"StateAggregation needs low < high; got {low}, {high}")
        self.n_features = _checks.check_positive_int(n_groups, "n_groups")

    def group(self, s) -> np.ndarray:
        """The group of each state, -1 outside ``[low, high)``; shape of ``s``."""
        s = np.asarray(s, dtype=float)
        g = np.floor((s - self.low) / (self.high - self.low) * self.n_features)
        inside = (s >= self.low) & (s < self.high)
        return np.where(inside, np.minimum(g, self.n_features - 1), -1).astype(np.int64)

    def __call__(self, s) -> np.ndarray:
        g = self.group(s)
        x = np.zeros((*g.shape, self.n_features))
        np.put_along_axis(x, np.maximum(g, 0)[..., None], (g >= 0)[..., None] * 1.0, axis=-1)
        return x


class RBF:
    r"""Gaussian radial basis functions, :math:`x_i(s) = \exp(-\|s - c_i\|^2 / (2\sigma^2))`.

    ``centres`` (d, k) in a ``k``-dimensional state space; ``sigma`` a scalar or (k,) (one
    width per dimension). States ``(..., k)`` -> ``(..., d)`` (``k = 1``: states ``(...)``).
    Sutton & Barto (2018), section 9.5.5.
    """

    def __init__(self, centres, sigma) -> None:
        c = np.asarray(centres, dtype=float)
        self.centres = c[:, None] if c.ndim == 1 else c
        if self.centres.ndim != 2:
            raise ValueError(f"centres must have shape (d, k); got {c.shape}")
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float),
                                     (self.centres.shape[1],)).copy()
        if not np.all(self.sigma > 0):
            raise ValueError(f"sigma must be positive; got {sigma!r}")
        self.n_features = self.centres.shape[0]

    def __call__(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        if self.centres.shape[1] == 1 and (s.ndim == 0 or s.shape[-1] != 1):
            s = s[..., None]
        z = (s[..., None, :] - self.centres) / self.sigma
        return np.exp(-0.5 * np.sum(z * z, axis=-1))


class TileCoder:
    r"""Tile coding: ``n_tilings`` offset grids over a box, one active tile per tiling.

    Each dimension :math:`k` of ``[low, high]`` is cut into ``n_tiles[k]`` intervals of width
    :math:`w_k`; tiling :math:`t` is that grid shifted by :math:`o_{t,k} w_k` with the
    asymmetric offsets of Sutton & Barto (section 9.5.4, after Miller & Glanz 1996),
    :math:`o_{t,k} = (t (2k + 1) \bmod n) / n` for ``n`` tilings (displacement vector
    1, 3, 5, ...), or :math:`t / n` in every dimension with ``offsets="uniform"``. A shifted
    grid needs one more tile per dimension to cover the box, so a tiling has
    :math:`\prod_k (n_k + 1)` tiles and the coder ``n_tilings`` times that features (8 tilings of
    8 x 8 over Mountain Car's box: 8 x 81 = 648).

    Points outside the box are clipped onto it: the upper edge ``high`` lies in the last tile,
    never past the end. The tile of a point in tiling :math:`t`:

    .. math:: i_k = \left\lfloor \frac{s_k - l_k}{w_k} + o_{t,k} \right\rfloor
              \in \{0, \dots, n_k\}

    With ``hash_size``, tile ``(t, i_1, ..., i_K)`` is hashed into ``0..hash_size - 1``
    (like Sutton's ``tiles3`` with an index hash table, but a fixed hash: collisions are
    possible, and accepted).

    Parameters
    ----------
    low, high : array (K,)
        The box.
    n_tiles : int or array (K,)
        Intervals per dimension (Sutton & Barto's Mountain Car: 8).
    n_tilings : int
        Number of tilings (8); a power of two with ``offsets="asymmetric"`` is the book's
        recommendation.

    ``active(s)`` returns the active tiles, ints of shape ``(..., n_tilings)``; calling the
    coder returns the binary features ``(..., n_features)``.
    """

    def __init__(self, low, high, n_tiles, n_tilings: int, *, offsets: str = "asymmetric",
                 hash_size: int | None = None) -> None:
        self.low = np.atleast_1d(np.asarray(low, dtype=float))
        self.high = np.atleast_1d(np.asarray(high, dtype=float))
        if self.low.shape != self.high.shape or self.low.ndim != 1:
            raise ValueError("low and high must be vectors of the same length")
        if not np.all(self.high > self.low):
            raise ValueError(f"TileCoder needs low < high in every dimension; got {low}, {high}")
        K = self.low.size
        tiles = np.broadcast_to(np.asarray(n_tiles), (K,))
        if not np.issubdtype(tiles.dtype, np.integer) or np.any(tiles < 1):
            raise ValueError(f"n_tiles must be positive integers; got {n_tiles!r}")
        self.n_tiles = tiles.astype(np.int64).copy()
        self.n_tilings = _checks.check_positive_int(n_tilings, "n_tilings")
        _checks.check_kind(offsets, ("asymmetric", "uniform"), "offsets")
        t = np.arange(self.n_tilings)[:, None]
        disp = 2 * np.arange(K)[None, :] + 1 if offsets == "asymmetric" else np.ones((1, K))
        #: (n_tilings, K): offset of each tiling, in tile widths, in [0, 1)
        self.offsets = ((t * disp) % self.n_tilings) / self.n_tilings
        self.width = (self.high - self.low) / self.n_tiles
        self.per_tiling = int(np.prod(self.n_tiles + 1))
        #: strides of the mixed-radix tile number inside one tiling
        self._strides = np.cumprod(np.r_[1, self.n_tiles[:-1] + 1]).astype(float)
        self._base = np.arange(self.n_tilings) * float(self.per_tiling)
        if hash_size is not None:
            hash_size = _checks.check_positive_int(hash_size, "hash_size")
        self.hash_size = hash_size
        self.n_features = hash_size if hash_size is not None else \
            self.n_tilings * self.per_tiling

    def coordinates(self, s) -> np.ndarray:
        """Tile coordinates, whole numbers as floats, ``(..., n_tilings, K)``, in ``0..n_k``."""
        s = np.asarray(s, dtype=float)
        if self.low.size == 1 and (s.ndim == 0 or s.shape[-1] != 1):
            s = s[..., None]
        if s.shape[-1] != self.low.size:
            raise ValueError(f"TileCoder over {self.low.size} dimensions got states of "
                             f"shape {s.shape}")
        u = (np.clip(s, self.low, self.high) - self.low) / self.width  # in [0, n_k]
        return np.floor(u[..., None, :] + self.offsets)  # float, whole numbers

    def active(self, s) -> np.ndarray:
        """The active tile of each tiling: ints ``(..., n_tilings)`` in ``0..n_features-1``."""
        within = self.coordinates(s) @ self._strides  # (..., n_tilings), the tile in its tiling
        if self.hash_size is None:
            return (within + self._base).astype(np.int64)
        key = (within.astype(np.uint64) * np.uint64(self.n_tilings)
               + np.arange(self.n_tilings, dtype=np.uint64))
        with np.errstate(over="ignore"):
            key = (key + np.uint64(0x9E3779B97F4A7C15)) * np.uint64(0xBF58476D1CE4E5B9)
            key ^= key >> np.uint64(31)
        return (key % np.uint64(self.hash_size)).astype(np.int64)

    def __call__(self, s) -> np.ndarray:
        r"""The features ``(..., n_features)``: :math:`x_i(s)` counts the tilings whose active
        tile is feature ``i`` (0 or 1 without hashing; a hash collision makes it 2 or more,
        so that :math:`\mathbf{w}^\top \mathbf{x}(s)` is the sum of ``w`` over
        :meth:`active`)."""
        idx = self.active(s)
        x = np.zeros((*idx.shape[:-1], self.n_features))
        flat = x.reshape(-1, self.n_features)
        rows = np.repeat(np.arange(flat.shape[0]), self.n_tilings)
        np.add.at(flat, (rows, idx.reshape(-1)), 1.0)
        return flat.reshape(x.shape)


def _feature_matrix(features, states) -> np.ndarray:
    """``features(states)`` for a feature map, ``features[states]`` for a matrix (S, d)."""
    if callable(features):
        return np.asarray(features(states), dtype=float)
    X = np.asarray(features, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"features must be a feature map or a matrix (S, d); got shape "
                         f"{X.shape}")
    return X[np.asarray(states, dtype=np.int64)]


# -------------------------------------------------------------------------------------------
# batches of transitions
# -------------------------------------------------------------------------------------------
class Transitions(NamedTuple):
    """A batch of transitions in time order; ``N`` rows.

    ``s`` and ``s2`` are ints ``(N,)`` or observations ``(N, k)``; ``terminated[i]``: ``s2[i]``
    is terminal (no bootstrapping from it); ``end[i]``: row ``i`` is the last of its episode
    (terminated or truncated).
    """

    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s2: np.ndarray
    terminated: np.ndarray
    end: np.ndarray


def _size(batch: Transitions) -> int:
    """The number of transitions (``len(batch)`` is the number of fields, 6)."""
    return int(np.shape(batch.r)[0])


def from_episodes(episodes) -> Transitions:
    """Transitions from a list of episodes of ``(s, a, r, s2, terminated)`` tuples (what
    :func:`rl101.td.collect_episodes` records); 4-tuples ``(s, a, r, s2)`` count as not
    terminated."""
    rows, ends = [], []
    for i, ep in enumerate(episodes):
        for j, tr in enumerate(ep):
            if len(tr) not in (4, 5):
                raise ValueError(f"episode {i}: a transition is (s, a, r, s2[, terminated]); "
                                 f"got {tr!r}")
            rows.append((tr[0], tr[1], float(tr[2]), tr[3], bool(tr[4]) if len(tr) == 5
                         else False))
            ends.append(j == len(ep) - 1)
    if not rows:
        raise ValueError("no transitions in these episodes")
    s, a, r, s2, term = zip(*rows, strict=True)
    return Transitions(np.array(s), np.array(a, dtype=np.int64), np.array(r, dtype=float),
                       np.array(s2), np.array(term, dtype=bool), np.array(ends, dtype=bool))


def _check_transitions(batch, who: str) -> Transitions:
    if isinstance(batch, list):
        batch = from_episodes(batch)
    if not isinstance(batch, Transitions):
        raise ValueError(f"{who} needs Transitions (or a list of episodes); got "
                         f"{type(batch).__name__}")
    N = _size(batch)
    for name in ("a", "r", "terminated", "end"):
        if np.shape(getattr(batch, name)) != (N,):
            raise ValueError(f"{who}: transitions.{name} must have shape ({N},)")
    if np.shape(batch.s)[0] != N or np.shape(batch.s2) != np.shape(batch.s):
        raise ValueError(f"{who}: s and s2 must have {N} rows of the same shape")
    if not np.all(np.isfinite(batch.r)):
        raise ValueError(f"{who}: rewards must be finite")
    return batch


def mdp_transitions(mdp: MDP) -> tuple[Transitions, np.ndarray]:
    r"""Every transition :math:`(s, a, s')` of a known MDP with :math:`P(s, a, s') > 0` from a
    non-terminal ``s``, and its probability as a weight: the "infinite data" batch.

    A least-squares fit weighted by ``P`` reproduces the expected backup exactly, so
    :func:`least_squares_q_iteration` on this batch with one-hot features is value iteration.
    Returns ``(Transitions, weights (N,))``.
    """
    S, A = mdp.shape
    P = mdp.dense_P()
    R = mdp.dense_R()
    live = ~mdp.terminal
    s, a, s2 = np.nonzero(P * live[:, None, None] > 0)
    term = mdp.terminal[s2]
    batch = Transitions(s, a, R[s, a, s2], s2, term, term.copy())
    return batch, P[s, a, s2]


# -------------------------------------------------------------------------------------------
# prediction: gradient Monte Carlo, semi-gradient TD(0), LSTD
# -------------------------------------------------------------------------------------------
def semi_gradient_td0_update(w, x, r: float, x2, done: bool, *, alpha: float,
                             gamma: float) -> np.ndarray:
    r"""One semi-gradient TD(0) update of linear weights, returned as a new vector.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[r + \gamma\,
              \mathbf{w}^\top \mathbf{x}(s') - \mathbf{w}^\top \mathbf{x}(s)\right]
              \mathbf{x}(s)

    without the :math:`\gamma \mathbf{w}^\top \mathbf{x}(s')` term when ``done`` (``s'``
    terminal, :math:`\hat v = 0` there). *Semi*-gradient: the target
    :math:`r + \gamma \hat v(s', \mathbf{w})` is treated as a constant; only
    :math:`\nabla_{\mathbf{w}} \hat v(s, \mathbf{w}) = \mathbf{x}(s)` is followed. The sign
    is ``+``: it is gradient *descent* on :math:`\frac12 [\text{target} - \hat v(s)]^2`,
    whose gradient is :math:`-[\text{target} - \hat v(s)]\,\mathbf{x}(s)`; the SCOOL deck's
    "computing V by gradient descent" slide writes ``V(x_{t+1}) <- V(x_t) - eta [...]``,
    which updates the wrong state with the wrong sign.

    With one-hot features this is tabular TD(0) (:func:`rl101.td.td0_update`): ``w`` is
    ``V``. ``w``, ``x``, ``x2`` (d,) -> (d,).

    Sutton & Barto (2018), section 9.3, equation 9.7 (the semi-gradient TD(0) box).
    """
    w = np.array(w, dtype=float)
    x = np.asarray(x, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    if w.ndim != 1 or x.shape != w.shape or x2.shape != w.shape:
        raise ValueError(f"semi_gradient_td0_update needs w, x, x2 of the same shape (d,); got "
                         f"{w.shape}, {x.shape}, {x2.shape}")
    alpha = _check_step(alpha)
    gamma = _checks.check_unit(gamma, "gamma")
    target = float(r) if done else float(r) + gamma * float(w @ x2)
    return w + alpha * (target - float(w @ x)) * x


def _single_index(features, batch: Transitions):
    """For features with at most one active feature of value 1 per state (one-hot,
    aggregation): the active index of ``s`` and ``s2`` (-1 for none), else ``None``."""
    if isinstance(features, StateAggregation):
        return features.group(batch.s), features.group(batch.s2)
    if isinstance(features, OneHot):
        return features.active(batch.s)[..., 0], features.active(batch.s2)[..., 0]
    return None


def semi_gradient_td0(transitions, features, *, gamma: float, alpha: float, w0=None,
                      callback: Callable[[int, np.ndarray], Any] | None = None) -> np.ndarray:
    r"""Semi-gradient TD(0) evaluation from recorded transitions, in their order.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[r + \gamma\,
              \hat v(s', \mathbf{w}) - \hat v(s, \mathbf{w})\right] \mathbf{x}(s)

    after every transition (:func:`semi_gradient_td0_update`); no bootstrapping from a
    terminal ``s'``. Prediction only: the trajectories do not depend on ``w``, so they can be
    recorded first (:func:`rl101.td.collect_episodes`,
    :func:`rl101.envs.approx.walk1000_transitions`).

    Parameters
    ----------
    transitions : Transitions or list of episodes
    features : feature map or ndarray (S, d)
        ``x(s)``; a matrix is indexed by integer states.
    gamma : float
    alpha : float
        Constant step size (Sutton & Barto's figure 9.2: 2e-4 with 10 groups).
    w0 : ndarray (d,), optional
        Initial weights (default 0); lets a long run be fed in chunks.
    callback : callable, optional
        ``callback(episode, w)`` at the end of every episode, with a copy of ``w``.

    Returns
    -------
    w : ndarray (d,)

    Sutton & Barto (2018), section 9.3.
    """
    batch = _check_transitions(transitions, "semi_gradient_td0")
    gamma = _checks.check_unit(gamma, "gamma")
    alpha = _check_step(alpha)
    fast = _single_index(features, batch)
    if fast is not None:  # one active binary feature: the update touches one weight
        d = features.n_features
        w = (np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")).tolist() + [0.0]
        g, g2 = (np.where(i < 0, d, i).tolist() for i in fast)  # index d: "no feature", 0
        r, term, end = batch.r.tolist(), batch.terminated.tolist(), batch.end.tolist()
        ep = 0
        for i in range(len(r)):
            gi = g[i]
            target = r[i] if term[i] else r[i] + gamma * w[g2[i]]
            if gi < d:
                w[gi] += alpha * (target - w[gi])
            if callback is not None and end[i]:
                callback(ep, np.array(w[:d]))
                ep += 1
        return np.array(w[:d])
    X = _feature_matrix(features, batch.s)
    X2 = _feature_matrix(features, batch.s2)
    d = X.shape[-1]
    w = np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")
    ep = 0
    for i in range(_size(batch)):
        target = batch.r[i] if batch.terminated[i] else batch.r[i] + gamma * (X2[i] @ w)
        w += alpha * (target - X[i] @ w) * X[i]
        if callback is not None and batch.end[i]:
            callback(ep, w.copy())
            ep += 1
    return w


def _returns(batch: Transitions, gamma: float) -> np.ndarray:
    """The return :math:`G_t` of every row, computed backwards inside each episode
    (:func:`rl101._units.returns_to_go` with the episode ends; a truncated episode's last row
    has return ``r``: nothing is bootstrapped)."""
    return returns_to_go(batch.r, gamma, end=batch.end)


def gradient_mc(transitions, features, *, gamma: float, alpha: float, w0=None) -> np.ndarray:
    r"""Gradient Monte Carlo evaluation: regress :math:`\hat v(S_t)` on the returns.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[G_t - \hat v(S_t,
              \mathbf{w})\right] \nabla \hat v(S_t, \mathbf{w}),
              \qquad \nabla \hat v = \mathbf{x}(S_t)

    for :math:`t = 0, 1, \dots` of every episode, after the episode (the target
    :math:`G_t` does not depend on ``w``: a true gradient method, converging to the
    :math:`\mu`-weighted least-squares fit of :math:`v_\pi`). Inputs as
    :func:`semi_gradient_td0`; returns ``w`` (d,).

    Sutton & Barto (2018), section 9.3, figure 9.1 (1000-state walk, 10 groups,
    :math:`\alpha = 2 \times 10^{-5}`, 100 000 episodes).
    """
    batch = _check_transitions(transitions, "gradient_mc")
    gamma = _checks.check_unit(gamma, "gamma")
    alpha = _check_step(alpha)
    G = _returns(batch, gamma)
    fast = _single_index(features, batch)
    if fast is not None:
        d = features.n_features
        w = (np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")).tolist()
        for gi, Gi in zip(fast[0].tolist(), G.tolist(), strict=True):
            if gi >= 0:
                w[gi] += alpha * (Gi - w[gi])
        return np.array(w)
    X = _feature_matrix(features, batch.s)
    w = np.zeros(X.shape[-1]) if w0 is None else _as_weights(w0, X.shape[-1], "w0")
    for i in range(_size(batch)):
        w += alpha * (G[i] - X[i] @ w) * X[i]
    return w


def _episodes(batch: Transitions) -> list[tuple[int, int]]:
    """``(start, stop)`` row ranges of the episodes of a batch (rows after the last ``end``
    form a last, unfinished episode)."""
    stops = (np.flatnonzero(batch.end) + 1).tolist()
    N = _size(batch)
    if not stops or stops[-1] != N:
        stops.append(N)
    return list(zip([0, *stops[:-1]], stops, strict=True))


def n_step_semi_gradient_td(transitions, features, *, n: int, gamma: float, alpha: float,
                            w0=None, callback: Callable[[int, np.ndarray], Any] | None = None
                            ) -> np.ndarray:
    r"""n-step semi-gradient TD evaluation from recorded episodes, in their order.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[G_{\tau:\tau+n} -
              \hat v(S_\tau, \mathbf{w})\right] \mathbf{x}(S_\tau), \qquad
              G_{\tau:\tau+n} = \sum_{i=\tau}^{h-1} \gamma^{i-\tau} r_i
              + \gamma^{h-\tau}\, \hat v(S_h, \mathbf{w}),\ h = \min(\tau + n, T)

    for :math:`\tau = 0, \dots, T-1` of each episode (:math:`r_i` is the reward of step
    :math:`i`, S&B's :math:`R_{i+1}`); the bootstrap term is dropped when :math:`S_h` is
    terminal (:math:`h = T` and the episode terminated), kept when a time limit cut the
    episode. Updates happen in the order of Sutton & Barto's online algorithm (update
    :math:`\tau` at time :math:`\tau + n - 1`, the last :math:`n - 1` at the episode's end),
    each bootstrap reading the current ``w``. ``n = 1`` is :func:`semi_gradient_td0`;
    :math:`n \ge T` is gradient Monte Carlo with updates during the episode; with one-hot
    features it is tabular n-step TD. Inputs as :func:`semi_gradient_td0` (``callback(episode,
    w)`` after every episode); returns ``w`` (d,). Many runs and step sizes at once:
    :func:`n_step_semi_gradient_td_runs`.

    Sutton & Barto (2018), section 7.1 (the n-step TD box) and section 9.4 (equation 9.15,
    figure 9.2, right).
    """
    batch = _check_transitions(transitions, "n_step_semi_gradient_td")
    n = _checks.check_positive_int(n, "n")
    gamma = _checks.check_unit(gamma, "gamma")
    alpha = _check_step(alpha)
    X = _feature_matrix(features, batch.s)
    X2 = _feature_matrix(features, batch.s2)
    d = X.shape[-1]
    w = np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")
    r = batch.r
    for ep, (start, stop) in enumerate(_episodes(batch)):
        T = stop - start
        for tau in range(T):
            h = min(tau + n, T)
            G = float(np.sum(gamma ** np.arange(h - tau) * r[start + tau:start + h]))
            if h < T:                                 # S_h is the state of row start + h
                G += gamma ** (h - tau) * float(X[start + h] @ w)
            elif not batch.terminated[stop - 1]:      # cut by a time limit: bootstrap
                G += gamma ** (h - tau) * float(X2[stop - 1] @ w)
            x = X[start + tau]
            w += alpha * (G - float(x @ w)) * x
        if callback is not None:
            callback(ep, w.copy())
    return w


def n_step_semi_gradient_td_runs(runs, features, *, n: int, gamma: float, alpha,
                                 callback: Callable[[int, np.ndarray], Any] | None = None
                                 ) -> np.ndarray:
    r""":func:`n_step_semi_gradient_td` for ``R`` independent runs and ``K`` step sizes at
    once, vectorised over both (the runs' episodes are processed in lock step).

    ``runs``: a list of ``R`` :class:`Transitions` (or lists of episodes), each with the same
    number of episodes ``E``; ``alpha``: a step size or an array (K,). Every (step size, run)
    pair is its own learner with weights ``W[k, r]``, started at 0; its updates are exactly
    those of :func:`n_step_semi_gradient_td` on run ``r`` with ``alpha[k]``.
    ``callback(episode, W)`` after episode ``e`` of every run, with ``W`` (K, R, d) (a view:
    copy it to keep it). Returns ``W`` (K, R, d). Features with a single active binary feature
    (:class:`StateAggregation`, :class:`OneHot`) update one weight per learner and step; other
    feature maps are evaluated densely.

    This is what Sutton & Barto's figure 9.2 (right) needs: 100 runs of 10 episodes for each
    of 10 values of ``n`` and a range of step sizes.
    """
    batches = [_check_transitions(b, "n_step_semi_gradient_td_runs") for b in runs]
    if not batches:
        raise ValueError("n_step_semi_gradient_td_runs needs at least one run")
    n = _checks.check_positive_int(n, "n")
    gamma = _checks.check_unit(gamma, "gamma")
    alphas = np.atleast_1d(np.asarray(alpha, dtype=float))
    if alphas.ndim != 1 or not np.all(np.isfinite(alphas)) or np.any(alphas < 0):
        raise ValueError(f"alpha must be a non-negative step size or an array (K,); got {alpha}")
    spans = [_episodes(b) for b in batches]
    E = len(spans[0])
    if any(len(sp) != E for sp in spans):
        raise ValueError("every run must have the same number of episodes; got "
                         f"{sorted({len(sp) for sp in spans})}")
    R, K = len(batches), len(alphas)
    single = isinstance(features, StateAggregation | OneHot)
    d = features.n_features if single else _feature_matrix(features, batches[0].s[:1]).shape[-1]
    W = np.zeros((K, R, d + 1 if single else d))       # single: column d is "no feature", 0
    rows = np.arange(R)
    for e in range(E):
        # -- episode e of every run, padded to the longest: states S_0..S_T, rewards -------
        T = np.array([sp[e][1] - sp[e][0] for sp in spans])
        Tmax = int(T.max())
        states = np.zeros((R, Tmax + 1) + np.shape(batches[0].s)[1:], dtype=batches[0].s.dtype)
        rew = np.zeros((R, Tmax + n))
        term = np.zeros(R, dtype=bool)
        for i, (b, (start, stop)) in enumerate(zip(batches, (sp[e] for sp in spans),
                                                   strict=True)):
            states[i, :stop - start] = b.s[start:stop]
            states[i, stop - start:] = b.s2[stop - 1]
            rew[i, :stop - start] = b.r[start:stop]
            term[i] = b.terminated[stop - 1]
        # the n rewards of every tau: sum_k gamma^k r_{tau+k} (zeros pad past T)
        Rn = np.zeros((R, Tmax))
        for k in range(min(n, Tmax)):
            Rn += gamma ** k * rew[:, k:k + Tmax]
        if single:
            g = (features.group(states) if isinstance(features, StateAggregation)
                 else features.active(states)[..., 0])
            g = np.where(g < 0, d, g)
        else:
            X = _feature_matrix(features, states)      # (R, Tmax + 1, d)
        for tau in range(Tmax):
            live = tau < T
            h = np.minimum(tau + n, T)
            discount = gamma ** (h - tau) * ((h < T) | ~term)
            if single:
                gt, gh = g[:, tau], g[rows, h]
                G = Rn[:, tau] + discount * W[:, rows, gh]
                W[:, rows, gt] += alphas[:, None] * (G - W[:, rows, gt]) * (live & (gt < d))
            else:
                x, xh = X[:, tau], X[rows, h]
                G = Rn[:, tau] + discount * np.einsum("krd,rd->kr", W, xh)
                delta = (G - np.einsum("krd,rd->kr", W, x)) * live
                W += alphas[:, None, None] * delta[..., None] * x[None]
        if callback is not None:
            callback(e, W[..., :d])
    return W[..., :d].copy()


def lstd(transitions, features, *, gamma: float, weights=None, reg: float = 0.0) -> np.ndarray:
    r"""Least-squares TD: solve for the TD fixed point of the batch in one step.

    .. math:: \mathbf{A} = \sum_i \rho_i\, \mathbf{x}_i (\mathbf{x}_i - \gamma
              \mathbf{x}'_i)^\top + \epsilon \mathbf{I}, \qquad
              \mathbf{b} = \sum_i \rho_i\, r_i \mathbf{x}_i, \qquad
              \mathbf{w}_{TD} = \mathbf{A}^{-1} \mathbf{b}

    with :math:`\mathbf{x}'_i = 0` when :math:`s'_i` is terminal, :math:`\rho_i` the optional
    ``weights`` and :math:`\epsilon` = ``reg``. This is where batch semi-gradient TD(0)
    converges (if it does): :math:`\mathbf{b} - \mathbf{A} \mathbf{w}` is the summed TD update.
    A singular :math:`\mathbf{A}` (features never visited) gets the least-squares minimum-norm
    solution. With one-hot features it is certainty-equivalence evaluation (solve the
    empirical model); the order of the transitions does not matter.

    Returns ``w`` (d,). Bradtke & Barto (1996); Sutton & Barto (2018), section 9.8.
    """
    batch = _check_transitions(transitions, "lstd")
    gamma = _checks.check_unit(gamma, "gamma")
    reg = _check_step(reg, "reg")
    X = _feature_matrix(features, batch.s)
    X2 = _feature_matrix(features, batch.s2) * (~batch.terminated)[:, None]
    rho = np.ones(_size(batch)) if weights is None else np.asarray(weights, dtype=float)
    if rho.shape != (_size(batch),) or np.any(rho < 0):
        raise ValueError(f"weights must be >= 0 with shape ({_size(batch)},)")
    A = (X * rho[:, None]).T @ (X - gamma * X2) + reg * np.eye(X.shape[1])
    b = (X * rho[:, None]).T @ batch.r
    return np.linalg.lstsq(A, b, rcond=None)[0]


# -------------------------------------------------------------------------------------------
# the projected Bellman fixed point, in expectation
# -------------------------------------------------------------------------------------------
def on_policy_distribution(mdp: MDP, policy) -> np.ndarray:
    r"""The on-policy state distribution :math:`\mu` (S,).

    Continuing MDP (no terminal state): the stationary distribution of :math:`P_\pi`
    (:math:`\mu^\top P_\pi = \mu^\top`; for a chain with several closed classes, the one
    reached from ``mdp.initial`` or the uniform start, averaged). Episodic: the expected
    number of visits per episode from ``mdp.initial`` normalised,
    :math:`\eta^\top = d_0^\top (I - P_\pi^{live})^{-1}` (Sutton & Barto, equation 9.2),
    0 on terminal states.
    """
    S, A = mdp.shape
    pol = as_policy_matrix(policy, S, A)
    P_pi = np.einsum("sa,sat->st", pol, mdp.dense_P())
    d0 = mdp.initial if getattr(mdp, "initial", None) is not None else np.full(S, 1.0 / S)
    d0 = np.asarray(d0, dtype=float)
    if mdp.terminal.any():
        live = ~mdp.terminal
        Pl = P_pi[np.ix_(live, live)]
        eta = np.zeros(S)
        eta[live] = np.linalg.solve((np.eye(live.sum()) - Pl).T, d0[live])
        if eta.sum() <= 0:
            raise ValueError("the episodes start in a terminal state: no on-policy visits")
        return eta / eta.sum()
    # the lazy chain (I + P) / 2 is aperiodic with the same stationary laws: its powers
    # converge, and d0 M^k tends to the stationary law that d0 leads to
    M = 0.5 * (np.eye(S) + P_pi)
    for _ in range(64):  # M^(2^k) tends to the limit of the lazy chain
        M2 = M @ M
        M2 /= M2.sum(axis=1, keepdims=True)  # rounding would otherwise grow like 2^k
        done = np.abs(M2 - M).max() < 1e-15
        M = M2
        if done:
            break
    mu = d0 @ M
    return mu / mu.sum()


def _policy_model(mdp: MDP, policy):
    S, A = mdp.shape
    pol = as_policy_matrix(policy, S, A)
    P = mdp.dense_P()
    P_pi = np.einsum("sa,sat->st", pol, P)
    r_pi = np.einsum("sa,sat,sat->s", pol, P, mdp.dense_R())
    live = ~mdp.terminal
    P_pi = P_pi * live[None, :] * live[:, None]  # terminal states are worth 0
    r_pi = r_pi * live
    return P_pi, r_pi


def _check_phi(Phi, S: int) -> np.ndarray:
    Phi = np.asarray(Phi, dtype=float)
    if Phi.ndim != 2 or Phi.shape[0] != S:
        raise ValueError(f"features must be a matrix ({S}, d); got shape {Phi.shape}")
    return Phi


def _check_mu(mu, mdp: MDP, policy) -> np.ndarray:
    S = mdp.shape[0]
    mu = on_policy_distribution(mdp, policy) if mu is None else np.asarray(mu, dtype=float)
    if mu.shape != (S,) or np.any(mu < 0) or mu.sum() <= 0:
        raise ValueError(f"mu must be a distribution over the {S} states")
    return mu / mu.sum()


def td_fixed_point(mdp: MDP, policy, features, *, mu=None) -> np.ndarray:
    r"""The TD fixed point :math:`\mathbf{w}_{TD}`: the solution of the projected Bellman
    equation :math:`\Phi \mathbf{w} = \Pi_\mu T_\pi (\Phi \mathbf{w})`.

    .. math:: \mathbf{A} = \Phi^\top D (I - \gamma P_\pi) \Phi, \quad
              \mathbf{b} = \Phi^\top D\, r_\pi, \quad \mathbf{w}_{TD} = \mathbf{A}^{-1}
              \mathbf{b}, \qquad D = \operatorname{diag}(\mu)

    (LSTD with infinite data). ``mu`` defaults to the on-policy distribution, for which
    :math:`\mathbf{A}` is positive definite and semi-gradient TD(0) converges here
    (Tsitsiklis & Van Roy 1997), with
    :math:`\|\Phi \mathbf{w}_{TD} - v_\pi\|_\mu \le \frac{1}{1-\gamma} \min_{\mathbf{w}}
    \|\Phi \mathbf{w} - v_\pi\|_\mu`. ``features`` (S, d) -> ``w`` (d,).

    Sutton & Barto (2018), sections 9.4 and 11.4.
    """
    S = mdp.shape[0]
    Phi = _check_phi(features, S)
    mu = _check_mu(mu, mdp, policy)
    P_pi, r_pi = _policy_model(mdp, policy)
    A = Phi.T @ (mu[:, None] * (Phi - mdp.gamma * P_pi @ Phi))
    b = Phi.T @ (mu * r_pi)
    return np.linalg.lstsq(A, b, rcond=None)[0]


def expected_td_iterates(mdp: MDP, policy, features, *, alpha: float, mu=None,
                         w0=None) -> Iterator[np.ndarray]:
    r"""Expected semi-gradient TD(0) ("semi-gradient DP") as a generator of weights.

    .. math:: \mathbf{w}_{k+1} = \mathbf{w}_k + \alpha\, \Phi^\top D
              \left(r_\pi + \gamma P_\pi \Phi \mathbf{w}_k - \Phi \mathbf{w}_k\right)

    the update of :func:`semi_gradient_td0` averaged over states drawn from :math:`\mu` and
    their transitions under :math:`\pi`. On-policy (:math:`\mu` the on-policy distribution)
    it converges to :func:`td_fixed_point` for a small enough ``alpha``; with another
    :math:`\mu` it may diverge: Baird's counterexample (uniform :math:`\mu`, target policy
    "solid"), Sutton & Barto's figure 11.2 (right). Yields ``w_1, w_2, ...`` (copies).
    """
    S = mdp.shape[0]
    Phi = _check_phi(features, S)
    alpha = _check_step(alpha)
    mu = _check_mu(mu, mdp, policy)
    P_pi, r_pi = _policy_model(mdp, policy)
    w = np.zeros(Phi.shape[1]) if w0 is None else _as_weights(w0, Phi.shape[1], "w0")
    M = Phi.T * mu
    while True:
        v = Phi @ w
        w = w + alpha * M @ (r_pi + mdp.gamma * P_pi @ v - v)
        yield w.copy()


def project(v, features, mu) -> np.ndarray:
    r"""The :math:`\mu`-weighted least-squares projection of a value vector onto the span of
    the features: :math:`\Pi v = \Phi (\Phi^\top D \Phi)^{-1} \Phi^\top D v` (S,).

    :math:`\Pi v` is the representable value function closest to ``v`` in
    :math:`\|u\|_\mu^2 = \sum_s \mu(s) u(s)^2`; the RL 101 deck's "projection step" of
    approximate Q-iteration is this projection on the sampled pairs. Sutton & Barto (2018),
    section 11.4.
    """
    v = np.asarray(v, dtype=float)
    Phi = _check_phi(features, v.shape[0])
    mu = np.asarray(mu, dtype=float)
    if mu.shape != v.shape or np.any(mu < 0):
        raise ValueError(f"mu must be non-negative with the shape {v.shape} of v")
    M = Phi.T * mu
    return Phi @ np.linalg.lstsq(M @ Phi, M @ v, rcond=None)[0]


# -------------------------------------------------------------------------------------------
# off-policy: semi-gradient TD and TDC on a continuing MDP (Baird)
# -------------------------------------------------------------------------------------------
def _off_policy_setup(mdp, features, behaviour, target, rng, n_steps, who):
    rng = _checks.check_rng(rng, who)
    n_steps = _checks.check_positive_int(n_steps, "n_steps")
    S, A = mdp.shape
    Phi = _check_phi(features, S)
    b = as_policy_matrix(behaviour, S, A)
    pi = as_policy_matrix(target, S, A)
    if np.any((pi > 0) & (b == 0)):
        raise ValueError(f"{who}: the behaviour policy must cover the target policy "
                         "(b(a|s) > 0 wherever pi(a|s) > 0)")
    return rng, n_steps, Phi, b, pi


def _off_policy_stream(mdp, b, pi, rng, n_steps):
    """``(s, rho, r, s2)`` along one behaviour trajectory, as Python lists."""
    S, A = mdp.shape
    P = mdp.dense_P()
    R = mdp.dense_R()
    d0 = mdp.initial if getattr(mdp, "initial", None) is not None else np.full(S, 1.0 / S)
    s = int(rng.choice(S, p=d0))
    u = rng.random((n_steps, 2))
    cb = np.cumsum(b, axis=1)
    cP = np.cumsum(P, axis=2)
    for t in range(n_steps):
        a = min(int(np.searchsorted(cb[s], u[t, 0] * cb[s, -1], side="right")), A - 1)
        s2 = min(int(np.searchsorted(cP[s, a], u[t, 1] * cP[s, a, -1], side="right")), S - 1)
        yield s, pi[s, a] / b[s, a], float(R[s, a, s2]), s2, bool(mdp.terminal[s2])
        s = s2


def off_policy_td(mdp: MDP, features, behaviour, target, *, n_steps: int, alpha: float,
                  rng: np.random.Generator, w0=None) -> np.ndarray:
    r"""Semi-gradient off-policy TD(0) along one trajectory of the behaviour policy.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \rho_t \delta_t \mathbf{x}_t,
              \qquad \delta_t = r_{t+1} + \gamma \mathbf{w}^\top \mathbf{x}_{t+1}
              - \mathbf{w}^\top \mathbf{x}_t, \qquad \rho_t = \frac{\pi(a_t|s_t)}{b(a_t|s_t)}

    Function approximation + bootstrapping + off-policy data: the deadly triad. On Baird's
    counterexample (:func:`rl101.envs.approx.baird`, ``alpha = 0.01``) the weights grow
    without bound although ``w = 0`` is exact. Returns the weights after every step,
    ``(n_steps + 1, d)`` (row 0 is ``w0``).

    Sutton & Barto (2018), section 11.1 (equation 11.2) and figure 11.2.
    """
    rng, n_steps, Phi, b, pi = _off_policy_setup(mdp, features, behaviour, target, rng,
                                                 n_steps, "off_policy_td")
    alpha = _check_step(alpha)
    d = Phi.shape[1]
    w = np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")
    out = np.empty((n_steps + 1, d))
    out[0] = w
    g = mdp.gamma
    for t, (s, rho, r, s2, term) in enumerate(_off_policy_stream(mdp, b, pi, rng, n_steps)):
        x = Phi[s]
        delta = r + (0.0 if term else g * Phi[s2] @ w) - x @ w
        w = w + alpha * rho * delta * x
        out[t + 1] = w
    return out


def tdc(mdp: MDP, features, behaviour, target, *, n_steps: int, alpha: float, beta: float,
        rng: np.random.Generator, w0=None) -> np.ndarray:
    r"""TDC (TD with gradient correction), a gradient-TD method: stable off-policy.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \rho_t \left(\delta_t \mathbf{x}_t
              - \gamma \mathbf{x}_{t+1} \mathbf{x}_t^\top \mathbf{v}\right), \qquad
              \mathbf{v} \leftarrow \mathbf{v} + \beta \rho_t
              \left(\delta_t - \mathbf{v}^\top \mathbf{x}_t\right) \mathbf{x}_t

    a stochastic gradient descent on the projected Bellman error, with :math:`\mathbf{v}`
    (second step size ``beta``) estimating :math:`\mathbb{E}[\mathbf{x}\mathbf{x}^\top]^{-1}
    \mathbb{E}[\rho \delta \mathbf{x}]`. On Baird's counterexample (``alpha = 0.005``,
    ``beta = 0.05``) the weights stay bounded. Returns ``(n_steps + 1, d)`` weights.

    Sutton et al. (2009); Sutton & Barto (2018), section 11.7, figure 11.5.
    """
    rng, n_steps, Phi, b, pi = _off_policy_setup(mdp, features, behaviour, target, rng,
                                                 n_steps, "tdc")
    alpha = _check_step(alpha)
    beta = _check_step(beta, "beta")
    d = Phi.shape[1]
    w = np.zeros(d) if w0 is None else _as_weights(w0, d, "w0")
    v = np.zeros(d)
    out = np.empty((n_steps + 1, d))
    out[0] = w
    g = mdp.gamma
    for t, (s, rho, r, s2, term) in enumerate(_off_policy_stream(mdp, b, pi, rng, n_steps)):
        x = Phi[s]
        x2 = np.zeros(d) if term else Phi[s2]
        delta = r + g * x2 @ w - x @ w
        w = w + alpha * rho * (delta * x - g * x2 * (x @ v))
        v = v + beta * rho * (delta - v @ x) * x
        out[t + 1] = w
    return out


# -------------------------------------------------------------------------------------------
# control: semi-gradient SARSA with tile coding
# -------------------------------------------------------------------------------------------
class LinearControl(NamedTuple):
    """The result of :func:`semi_gradient_sarsa`."""

    w: np.ndarray        #: (A, n_features): q(s, a) = sum of w[a, active tiles of s]
    history: np.ndarray  #: one row per episode: return, length, terminated


def _greedy(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Greedy actions of rows ``q`` (n, A), ties broken by the uniform draws ``u`` (n,)."""
    best = q == q.max(axis=-1, keepdims=True)
    k = best.sum(axis=-1)
    pick = np.minimum((u * k).astype(np.int64), k - 1)  # the pick-th tied action
    return np.argmax(np.cumsum(best, axis=-1) > pick[..., None], axis=-1)


def semi_gradient_sarsa(env, tiles: TileCoder, *, n_episodes: int, alpha: float,
                        rng: np.random.Generator, gamma: float = 1.0, epsilon: float = 0.0,
                        max_steps: int | None = None, w0=None) -> LinearControl:
    r"""Episodic semi-gradient SARSA with tile-coded action values, in a Gymnasium env.

    .. math:: \mathbf{w}_a \leftarrow \mathbf{w}_a + \alpha \left[r + \gamma\,
              \hat q(s', a', \mathbf{w}) - \hat q(s, a, \mathbf{w})\right]
              \mathbf{x}(s), \qquad \hat q(s, a) = \sum_{i \in \text{tiles}(s)} w_{a,i}

    with :math:`a'` :math:`\varepsilon`-greedy in :math:`s'` (ties broken at random) and no
    bootstrapping when :math:`s'` is terminal; a truncated episode (``truncated``) is cut
    without that terminal update. ``alpha`` is per update: Sutton & Barto's
    :math:`\alpha = 0.5/8` with 8 tilings is ``alpha=0.5 / 8``.

    Gymnasium's ``MountainCar-v0`` stops episodes at 200 steps; the book's episodes are not cut:
    pass ``gymnasium.make("MountainCar-v0", max_episode_steps=10_000)`` (or the unwrapped
    env with ``max_steps``). :func:`mountain_car_sarsa` runs many cars at once.

    Returns :class:`LinearControl` ``(w (A, n_features), history)``.

    Sutton & Barto (2018), section 10.1 (episodic semi-gradient SARSA box), example 10.1.
    """
    rng = _checks.check_rng(rng, "semi_gradient_sarsa")
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes")
    gamma = _checks.check_unit(gamma, "gamma")
    alpha = _check_step(alpha)
    epsilon = _checks.check_unit(epsilon, "epsilon")
    cap = mf.check_max_steps(max_steps)
    A = int(env.action_space.n)
    w = np.zeros((A, tiles.n_features)) if w0 is None else np.array(w0, dtype=float)
    if w.shape != (A, tiles.n_features):
        raise ValueError(f"w0 must have shape ({A}, {tiles.n_features}); got {w.shape}")
    history = mf.new_history(n_episodes)
    draw = mf.uniform_stream(rng).__next__

    def choose(idx) -> int:
        if epsilon > 0 and draw() < epsilon:
            return int(draw() * A)
        return int(_greedy(w[:, idx].sum(axis=1), np.array(draw())))

    for ep in range(n_episodes):
        obs, _ = env.reset(seed=int(rng.integers(2**31))) if ep == 0 else env.reset()
        idx = tiles.active(obs)
        a = choose(idx)
        ret, n, terminated = 0.0, 0, False
        while n < cap:
            obs2, r, terminated, truncated, _ = env.step(a)
            ret += float(r)
            n += 1
            q = w[a, idx].sum()
            # the semi-gradient of q = sum_i w[a, idx_i] is x(s): a tile index repeated by a
            # hash collision counts twice, hence np.add.at (w[a, idx] += ... adds it once)
            if terminated:
                np.add.at(w[a], idx, alpha * (r - q))
                break
            idx2 = tiles.active(obs2)
            a2 = choose(idx2)
            np.add.at(w[a], idx, alpha * (r + gamma * w[a2, idx2].sum() - q))
            if truncated:
                break
            idx, a = idx2, a2
        history[ep] = (ret, n, terminated)
    return LinearControl(w, history)


class MountainCarRuns(NamedTuple):
    """The result of :func:`mountain_car_sarsa`."""

    steps: np.ndarray       #: (n_runs, n_episodes) steps of each episode
    w: np.ndarray           #: (n_runs, 3, n_features) final weights
    snapshots: dict         #: episode -> (3, n_features) weights of run 0 after it
    tiles: TileCoder        #: the tile coder used


def mountain_car_tiles(n_tilings: int = 8, n_tiles: int = 8) -> TileCoder:
    """Sutton & Barto's tile coder for Mountain Car: ``n_tilings`` tilings of
    ``n_tiles x n_tiles`` over position x velocity (8 x 81 = 648 features)."""
    from rl101.envs.approx import MountainCarVec

    return TileCoder(MountainCarVec.low, MountainCarVec.high, n_tiles, n_tilings)


def mountain_car_sarsa(*, n_runs: int, n_episodes: int, alpha,
                       rng: np.random.Generator, n_tilings: int = 8, n_tiles: int = 8,
                       epsilon: float = 0.0, gamma: float = 1.0, max_steps: int = 100_000,
                       snapshot_episodes=()) -> MountainCarRuns:
    r"""Semi-gradient SARSA on Mountain Car, ``n_runs`` independent runs at once.

    The algorithm of :func:`semi_gradient_sarsa` (tile coding, :math:`\varepsilon`-greedy with
    random tie-breaking, :math:`\hat q` initialised to 0, which is optimistic since every
    reward is -1) for a batch of cars (:class:`rl101.envs.approx.MountainCarVec`: Gymnasium's
    dynamics, no 200-step limit). Each run proceeds through its own episodes; the batch steps
    until every run has finished ``n_episodes``. ``alpha`` is per update (``0.5 / 8``), a
    float or one per run, shape ``(n_runs,)`` (several step sizes in one batch: the
    figure's three curves cost one pass). ``max_steps`` caps one episode (a safety net, never
    reached at the book's settings; a capped episode ends without bootstrapping).

    Returns :class:`MountainCarRuns`: ``steps`` (n_runs, n_episodes) for figure 10.2, the final
    weights, and the weights of run 0 after each episode of ``snapshot_episodes`` (figure
    10.1: :math:`-\max_a \hat q` is the cost-to-go).

    Sutton & Barto (2018), example 10.1, figures 10.1 and 10.2.
    """
    from rl101.envs.approx import MountainCarVec

    rng = _checks.check_rng(rng, "mountain_car_sarsa")
    n_runs = _checks.check_positive_int(n_runs, "n_runs")
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes")
    alphas = np.broadcast_to(np.asarray(alpha, dtype=float), (n_runs,)).copy() \
        if np.ndim(alpha) <= 1 and np.size(alpha) in (1, n_runs) else None
    if alphas is None or not np.all(np.isfinite(alphas) & (alphas >= 0)):
        raise ValueError(f"alpha must be a number >= 0 or one per run ({n_runs},); got "
                         f"{alpha!r}")
    epsilon = _checks.check_unit(epsilon, "epsilon")
    gamma = _checks.check_unit(gamma, "gamma")
    max_steps = _checks.check_positive_int(max_steps, "max_steps")
    tiles = mountain_car_tiles(n_tilings, n_tiles)
    A, F = MountainCarVec.n_actions, tiles.n_features
    wanted = {int(e) for e in snapshot_episodes}
    w = np.zeros(n_runs * A * F)                  # flat: w[(run * A + a) * F + tile]
    run_base = (np.arange(n_runs) * A * F)[:, None]  # (n, 1)
    act_base = (np.arange(A) * F)[None, :, None]     # (1, A, 1)

    def choose(flat_idx):
        """flat_idx (n, A, n_tilings) -> q (n, A) and the epsilon-greedy actions (n,)."""
        q = w[flat_idx].sum(axis=2)
        best = q == q.max(axis=1, keepdims=True)
        a = np.argmax(best * (1.0 + rng.random((n_runs, A))), axis=1)  # uniform among ties
        if epsilon > 0:
            explore = rng.random(n_runs) < epsilon
            a = np.where(explore, rng.integers(0, A, n_runs), a)
        return q, a

    # tiles.active without its argument checks (the cars never leave the box): the tile of
    # each tiling, offset by its run's and each action's block of w
    scale = 1.0 / tiles.width
    offsets = tiles.offsets[None]                                    # (1, n_tilings, 2)
    block = (run_base[:, :, None] + act_base + tiles._base[None, None, :]).astype(float)
    stride = float(tiles.n_tiles[0] + 1)

    def flat(obs):
        c = np.floor(((obs - tiles.low) * scale)[:, None, :] + offsets)  # (n, n_tilings, 2)
        return (block + (c[..., 0] + stride * c[..., 1])[:, None, :]).astype(np.int64)

    rows = np.arange(n_runs)
    cars = MountainCarVec(n_runs)
    fidx = flat(cars.reset(rng))
    _, a = choose(fidx)
    episode = np.zeros(n_runs, dtype=np.int64)
    length = np.zeros(n_runs, dtype=np.int64)
    steps = np.zeros((n_runs, n_episodes), dtype=np.int64)
    snapshots = {}
    learning = np.ones(n_runs, dtype=bool)
    step_size = alphas.copy()
    while learning.any():
        obs2, r, done = cars.step(a)
        length += 1
        done |= length >= max_steps
        if done.any():  # restart the finished cars now; their update does not bootstrap
            finished = np.flatnonzero(done & learning)
            steps[finished, episode[finished]] = length[finished]
            episode[finished] += 1
            length[done] = 0
            obs2 = cars.reset(rng, done)
        fidx2 = flat(obs2)
        q2, a2 = choose(fidx2)
        taken = fidx[rows, a]                                        # (n, n_tilings)
        target = r + np.where(done, 0.0, gamma * q2[rows, a2])
        # one tile per tiling, tilings in disjoint blocks: no index repeats within a row
        w[taken] += (step_size * (target - w[taken].sum(axis=1)))[:, None]
        if done[0] and int(episode[0]) in wanted and learning[0]:
            snapshots[int(episode[0])] = w[: A * F].reshape(A, F).copy()
        learning &= episode < n_episodes
        step_size = np.where(learning, alphas, 0.0)
        fidx, a = fidx2, a2
    return MountainCarRuns(steps, w.reshape(n_runs, A, F), snapshots, tiles)


# -------------------------------------------------------------------------------------------
# batch control: approximate / least-squares Q-iteration, fitted Q-iteration
# -------------------------------------------------------------------------------------------
class QIteration(NamedTuple):
    """The result of :func:`approximate_q_iteration`."""

    theta: np.ndarray  #: (A, d): Q(s, a) = theta[a] . x(s)
    info: dict         #: n_iter, deltas (||theta_{n+1} - theta_n||_inf), history (optional)


def _fit_per_action(X, a, y, rho, A):
    """argmin_theta sum_i rho_i (y_i - theta[a_i] . x_i)^2: one weighted least squares per
    action (the features of (s, a) are x(s) in block a); minimum-norm where singular."""
    theta = np.zeros((A, X.shape[1]))
    sq = np.sqrt(rho)
    for b in range(A):
        m = a == b
        if m.any():
            theta[b] = np.linalg.lstsq(X[m] * sq[m, None], y[m] * sq[m], rcond=None)[0]
    return theta


def approximate_q_iteration(transitions, features, *, n_actions: int, gamma: float,
                            n_iter: int, alpha: float = 1.0, weights=None, theta0=None,
                            tol: float | None = None, keep_history: bool = False
                            ) -> QIteration:
    r"""Approximate Q-iteration with linear features on a batch of transitions.

    The RL 101 deck's three steps (after Busoniu et al. 2010), for :math:`n = 0, 1, \dots`:

    1. *update* on every sample :math:`l`:
       :math:`q_l = (1 - \alpha)\, \hat Q_n(s_l, a_l) + \alpha \bigl(r_l + \gamma
       \max_{a'} \hat Q_n(s'_l, a')\bigr)` (no max term when :math:`s'_l` is terminal);
    2. *projection* back onto the representable functions, by least squares:

       .. math:: \theta_{n+1} = \operatorname*{arg\,min}_{\theta} \sum_l \rho_l
                 \left(q_l - \theta^\top F(s_l, a_l)\right)^2

       (an **arg min**: the deck's "offline least squares" slide writes argmax, which would
       have no solution);
    3. stop after ``n_iter`` iterations or when :math:`\|\theta_{n+1} - \theta_n\|_\infty <`
       ``tol``.

    With ``alpha = 1`` it is offline least-squares Q-iteration
    (:func:`least_squares_q_iteration`). Features: :math:`F(s, a) = \mathbf{e}_a \otimes
    \mathbf{x}(s)`, one weight vector per action, ``theta`` (A, d), so the fit splits into one
    least-squares problem per action. With one-hot ``x`` and the weighted batch of
    :func:`mdp_transitions` each iteration is exactly one sweep of value iteration. Not a
    contraction in general: convergence depends "case to case on dynamics, feature vectors and
    projections" (the deck).

    Parameters
    ----------
    transitions : Transitions
    features : feature map or ndarray (S, d)
    n_actions : int
    gamma : float
    n_iter : int
        Maximum number of iterations.
    alpha : float in (0, 1]
    weights : ndarray (N,), optional
        :math:`\rho_l` (default 1).
    theta0 : ndarray (A, d), optional
        Default 0.
    tol : float, optional
    keep_history : bool
        Keep every ``theta_n`` in ``info["history"]``.

    Returns :class:`QIteration` ``(theta (A, d), info)``.
    """
    batch = _check_transitions(transitions, "approximate_q_iteration")
    A = _checks.check_positive_int(n_actions, "n_actions")
    gamma = _checks.check_unit(gamma, "gamma")
    n_iter = _checks.check_positive_int(n_iter, "n_iter")
    alpha = _checks.check_unit(alpha, "alpha")
    if alpha == 0:
        raise ValueError("alpha must lie in (0, 1]: alpha = 0 never moves")
    X = _feature_matrix(features, batch.s)
    X2 = _feature_matrix(features, batch.s2)
    a = np.asarray(batch.a, dtype=np.int64)
    if a.size and (a.min() < 0 or a.max() >= A):
        raise ValueError(f"actions must lie in 0..{A - 1}")
    rho = np.ones(_size(batch)) if weights is None else np.asarray(weights, dtype=float)
    if rho.shape != (_size(batch),) or np.any(rho < 0):
        raise ValueError(f"weights must be >= 0 with shape ({_size(batch)},)")
    d = X.shape[1]
    theta = np.zeros((A, d)) if theta0 is None else np.array(theta0, dtype=float)
    if theta.shape != (A, d):
        raise ValueError(f"theta0 must have shape ({A}, {d}); got {theta.shape}")
    cont = ~batch.terminated
    deltas, history = [], []
    for _ in range(n_iter):
        q_next = (X2 @ theta.T).max(axis=1)                  # max_a' Q_n(s', a')
        sample = batch.r + gamma * np.where(cont, q_next, 0.0)
        q_now = np.einsum("nd,nd->n", X, theta[a])
        target = (1 - alpha) * q_now + alpha * sample        # 1. update
        new = _fit_per_action(X, a, target, rho, A)          # 2. projection (arg min)
        deltas.append(float(np.abs(new - theta).max()))
        theta = new
        if keep_history:
            history.append(theta.copy())
        if tol is not None and deltas[-1] < tol:             # 3. stopping rule
            break
    info = {"n_iter": len(deltas), "deltas": deltas}
    if keep_history:
        info["history"] = history
    return QIteration(theta, info)


def least_squares_q_iteration(transitions, features, *, n_actions: int, gamma: float,
                              n_iter: int, **kwargs) -> QIteration:
    r"""Offline least-squares Q-iteration: :func:`approximate_q_iteration` with
    ``alpha = 1``,

    .. math:: \theta_{n+1} = \operatorname*{arg\,min}_\theta \sum_l
              \Bigl(r_l + \gamma \max_{a'} \theta_n^\top F(s'_l, a')
              - \theta^\top F(s_l, a_l)\Bigr)^2 .
    """
    return approximate_q_iteration(transitions, features, n_actions=n_actions, gamma=gamma,
                                   n_iter=n_iter, alpha=1.0, **kwargs)


class FittedQ:
    """The action-value function learned by :func:`fitted_q_iteration`.

    ``predict(states) -> (N, A)``; ``act(state) -> int`` (greedy); ``info`` holds
    ``n_iter`` and ``deltas`` (the largest change of Q on the batch per iteration).
    """

    def __init__(self, regressor, n_actions: int, info: dict) -> None:
        self.regressor = regressor
        self.n_actions = n_actions
        self.info = info

    def predict(self, states) -> np.ndarray:
        s = np.asarray(states, dtype=float)
        s = s[:, None] if s.ndim == 1 else s
        if self.regressor is None:
            return np.zeros((s.shape[0], self.n_actions))
        return _predict_all(self.regressor, s, self.n_actions)

    def act(self, state) -> int:
        return int(np.argmax(self.predict(np.atleast_2d(np.asarray(state, dtype=float)))[0]))


def _predict_all(reg, s: np.ndarray, A: int) -> np.ndarray:
    N = s.shape[0]
    inputs = np.concatenate([np.repeat(s, A, axis=0),
                             np.tile(np.arange(A), N)[:, None].astype(float)], axis=1)
    return reg.predict(inputs).reshape(N, A)


def fitted_q_iteration(transitions, *, n_actions: int, gamma: float, n_iter: int,
                       rng: np.random.Generator, n_estimators: int = 50,
                       min_samples_split: int = 2, regressor=None) -> FittedQ:
    r"""Fitted Q-iteration (Ernst, Geurts & Wehenkel 2005) with extra-trees.

    The RL 101 deck's "offline non-parametric approximate Q-iteration": for
    :math:`n = 0, 1, \dots`, build the regression set
    :math:`\{((s_l, a_l),\, r_l + \gamma \max_{a'} \hat Q_n(s'_l, a'))\}` (no max term when
    :math:`s'_l` is terminal) and fit :math:`\hat Q_{n+1}` by supervised learning, here an
    ensemble of extremely randomised trees (Geurts et al. 2006) on the inputs
    ``(state..., action)``. Riedmiller's NFQ (2005) is the same loop with a neural network
    (chapter 8). Trees average targets: the iteration cannot blow up, unlike linear
    extrapolation.

    Parameters
    ----------
    transitions : Transitions
        Observations ``s`` (N, k) or (N,).
    n_actions, gamma, n_iter : as in :func:`approximate_q_iteration`
    rng : numpy.random.Generator
        Seeds the trees (``random_state`` drawn from it at every iteration).
    n_estimators, min_samples_split : int
        Ernst et al.'s M = 50 trees, :math:`n_{min} = 2`.
    regressor : callable, optional
        ``regressor(random_state) -> an unfitted scikit-learn regressor`` (default
        ``ExtraTreesRegressor``).

    Returns :class:`FittedQ`.
    """
    batch = _check_transitions(transitions, "fitted_q_iteration")
    rng = _checks.check_rng(rng, "fitted_q_iteration")
    A = _checks.check_positive_int(n_actions, "n_actions")
    gamma = _checks.check_unit(gamma, "gamma")
    n_iter = _checks.check_positive_int(n_iter, "n_iter")
    if regressor is None:
        from sklearn.ensemble import ExtraTreesRegressor  # lazy: scikit-learn is heavy

        n_est = _checks.check_positive_int(n_estimators, "n_estimators")
        n_min = _checks.check_positive_int(min_samples_split, "min_samples_split")

        def regressor(seed):
            return ExtraTreesRegressor(n_estimators=n_est, min_samples_split=max(n_min, 2),
                                       max_features=None, random_state=seed, n_jobs=1)

    s = np.asarray(batch.s, dtype=float)
    s = s[:, None] if s.ndim == 1 else s
    s2 = np.asarray(batch.s2, dtype=float)
    s2 = s2[:, None] if s2.ndim == 1 else s2
    inputs = np.concatenate([s, np.asarray(batch.a, dtype=float)[:, None]], axis=1)
    cont = ~batch.terminated
    reg, deltas, prev = None, [], np.zeros(_size(batch))
    for _ in range(n_iter):
        q_next = np.zeros(_size(batch)) if reg is None else _predict_all(reg, s2, A).max(axis=1)
        y = batch.r + gamma * np.where(cont, q_next, 0.0)
        reg = regressor(int(rng.integers(2**31)))
        reg.fit(inputs, y)
        fitted = reg.predict(inputs)
        deltas.append(float(np.abs(fitted - prev).max()))
        prev = fitted
    return FittedQ(reg, A, {"n_iter": n_iter, "deltas": deltas})
