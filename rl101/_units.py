r"""The numpy units shared by the learners of chapters 7-11, defined once (no torch here, so
that the linear function-approximation chapter imports them without loading torch).

* :func:`returns_to_go` -- :math:`\zeta_t = r_t + \gamma\, \zeta_{t+1}`, backwards, for one
  episode, a batch of runs, or several episodes laid end to end (``end``);
* :func:`invert_cdf` / :func:`sample_index` -- one categorical draw per row from one uniform
  of ``rng`` per row (every sampler of the deep and policy-gradient learners);
* :class:`OneHot` -- the one-hot encoding :math:`\mathbf e_s` (``fa.OneHot`` is this class;
  :class:`rl101.dqn.OneHot` wraps an environment with it).

Private to the reference learners: the grading kernel withholds it with them
(:data:`rl101.instructor.kernel_view.WITHHELD_MODULES`); the chapter modules re-export the
public names.
"""

from __future__ import annotations

import numpy as np

from rl101 import _checks

__all__ = ["OneHot", "invert_cdf", "returns_to_go", "sample_index"]


def returns_to_go(rewards, gamma: float, *, last_value=0.0, end=None) -> np.ndarray:
    r"""The returns-to-go :math:`\zeta_t = \sum_{j \ge t} \gamma^{j - t} r_j`, accumulated
    **backwards**:

    .. math:: \zeta_{T} = v_{\text{last}}, \qquad \zeta_t = r_t + \gamma\, \zeta_{t+1}

    ``rewards`` (T,) for one episode, or (T, R) for R runs side by side (time first) -> the
    same shape. ``last_value`` (a float, or (R,)) completes an episode cut by a time limit
    (the estimated value of the state where it stopped; 0 when it terminated). ``end`` (T,)
    bool: several episodes laid end to end, ``end[t]`` marking the last step of one (the
    accumulator restarts at 0 there; ``last_value`` only completes the last episode).

    The order matters: the Aguzzi deck's loop ``for t = 1..T: G <- r_t + gamma G`` runs
    forwards and so computes :math:`\sum_{j \le t} \gamma^{t-j} r_j`, the discounted *past*
    rewards, which the action :math:`a_t` cannot have caused. For the SCOOL deck's ``Q_{k,t}``
    (gamma = 0.9, rewards 1, 0, 2): ``returns_to_go([1, 0, 2], 0.9)`` = ``[2.62, 1.8, 2.0]``.
    Sutton & Barto (2018), equation (3.9).
    """
    gamma = _checks.check_gamma(gamma, "returns_to_go")
    r = np.asarray(rewards, dtype=float)
    if r.ndim not in (1, 2):
        raise ValueError(f"rewards must be (T,) or (T, R); got shape {r.shape}")
    if end is not None:
        end = np.asarray(end, dtype=bool)
        if end.shape != r.shape[:1]:
            raise ValueError(f"end must have shape {r.shape[:1]}; got {end.shape}")
    out = np.empty_like(r)
    g = np.broadcast_to(np.asarray(last_value, dtype=float), r.shape[1:]).copy()
    for t in range(r.shape[0] - 1, -1, -1):
        if end is not None and end[t] and t < r.shape[0] - 1:
            g = np.zeros_like(g)  # the next row starts another episode: nothing flows back
        g = r[t] + gamma * g
        out[t] = g
    return out


def invert_cdf(cdf, u) -> np.ndarray:
    r"""Categorical draws by inversion: :math:`a = \#\{k : F_k < u\, F_{A-1}\}`, capped at
    ``A - 1`` against rounding. ``cdf`` (..., A) cumulative sums of (unnormalised)
    probabilities; ``u`` (..., 1) or broadcastable uniforms in [0, 1) -> (...,) ints."""
    cdf = np.asarray(cdf, dtype=float)
    u = np.asarray(u, dtype=float)
    return np.minimum((cdf < u * cdf[..., -1:]).sum(axis=-1), cdf.shape[-1] - 1)


def sample_index(probs, rng: np.random.Generator) -> np.ndarray | int:
    r"""One action per row of ``probs`` (N, A) -> (N,) ints, or one of a vector (A,) -> an int,
    :math:`a \sim p`, from one uniform draw of ``rng`` per row (:func:`invert_cdf`). Rows need
    not be normalised (their sum is the scale); a zero entry is never drawn."""
    _checks.check_rng(rng, "sample_index")
    p = np.asarray(probs, dtype=float)
    if p.ndim not in (1, 2) or p.shape[-1] == 0:
        raise ValueError(f"probs must be (A,) or (N, A) with A >= 1; got shape {p.shape}")
    if np.any(p < 0) or not np.all(np.isfinite(p)):
        raise ValueError("probs must be finite and >= 0")
    if p.ndim == 1:
        return int(invert_cdf(np.cumsum(p), rng.random(1)))
    return invert_cdf(np.cumsum(p, axis=1), rng.random((p.shape[0], 1)))


class OneHot:
    r"""The table as a feature map: :math:`\mathbf{x}(s) = \mathbf{e}_{s - \text{start}} \in
    \{0, 1\}^n`.

    With these features every linear method reduces to its tabular counterpart (semi-gradient
    TD(0) to TD(0), LSTD to certainty-equivalence evaluation, least-squares Q-iteration to
    value iteration), and an MLP on them can represent any table. States ``(...)`` ints in
    ``start .. start + n - 1`` -> ``(..., n)`` of ``dtype``. ``start`` is the first state of a
    ``gymnasium.spaces.Discrete(n, start=start)`` space (slot 0).
    """

    def __init__(self, n: int, *, start: int = 0, dtype=np.float64) -> None:
        self.n_features = _checks.check_positive_int(n, "n")
        if not _checks.is_int(start):
            raise TypeError(f"OneHot: start must be an integer; got {start!r}")
        self.start = int(start)
        self.dtype = np.dtype(dtype)

    def active(self, s) -> np.ndarray:
        """Index of the single active feature, shape ``(..., 1)``."""
        s = np.asarray(s)
        if s.size and (s.min() < self.start or s.max() >= self.start + self.n_features):
            raise ValueError(f"OneHot({self.n_features}): states must lie in "
                             f"{self.start}..{self.start + self.n_features - 1}")
        return (s.astype(np.int64) - self.start)[..., None]

    def __call__(self, s) -> np.ndarray:
        idx = self.active(s)
        x = np.zeros(idx.shape[:-1] + (self.n_features,), dtype=self.dtype)
        np.put_along_axis(x, idx, 1, axis=-1)
        return x
