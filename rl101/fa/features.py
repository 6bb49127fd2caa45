r"""Feature maps of the linear methods (the one-hot table, state aggregation, radial basis
functions, tile coding) and the checks of weights and step sizes; part of :mod:`rl101.fa`.
"""

from __future__ import annotations

import numpy as np

from rl101 import _checks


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

    :math:`\phi_g(x) = 1` if :math:`x` falls in group :math:`g`, else 0; states outside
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
    r"""Gaussian radial basis functions, :math:`\phi_i(x) = \exp(-\|x - c_i\|^2 / (2\sigma^2))`.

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

    ``active(states)`` returns the active tiles, ints of shape ``(..., n_tilings)``; calling the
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
        r"""The features ``(..., n_features)``: :math:`\phi_i(x)` counts the tilings whose active
        tile is feature ``i`` (0 or 1 without hashing; a hash collision makes it 2 or more,
        so that :math:`\mathbf{w}^\top \boldsymbol\phi(x)` is the sum of ``w`` over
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
