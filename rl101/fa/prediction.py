r"""Linear prediction: transitions, semi-gradient TD(0), gradient Monte Carlo, n-step
semi-gradient TD, LSTD, the TD fixed point and its expected iterates, off-policy TD and
TDC; part of :mod:`rl101.fa`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import numpy as np

from rl101 import _checks
from rl101._units import OneHot, returns_to_go
from rl101.fa.features import StateAggregation, _as_weights, _check_step, _feature_matrix
from rl101.mdp import MDP, as_policy_matrix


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
    r"""Every transition :math:`(x, a, x')` of a known MDP with :math:`P(x, a, x') > 0` from a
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
              \mathbf{w}^\top \boldsymbol\phi(x') - \mathbf{w}^\top \boldsymbol\phi(x)\right]
              \boldsymbol\phi(x)

    without the :math:`\gamma \mathbf{w}^\top \boldsymbol\phi(x')` term when ``done`` (:math:`x'`
    terminal, :math:`\hat v = 0` there). *Semi*-gradient: the target
    :math:`r + \gamma \hat v(x', \mathbf{w})` is treated as a constant; only
    :math:`\nabla_{\mathbf{w}} \hat v(x, \mathbf{w}) = \boldsymbol\phi(x)` is followed. The sign
    is ``+``: it is gradient *descent* on :math:`\frac12 [\text{target} - \hat v(x)]^2`,
    whose gradient is :math:`-[\text{target} - \hat v(x)]\,\boldsymbol\phi(x)`; the SCOOL deck's
    "computing V by gradient descent" slide writes ``V(x_{t+1}) <- V(x_t) - eta [...]``,
    which updates the wrong state with the wrong sign.

    With one-hot features this is tabular TD(0) (:func:`rl101.td.td0_update`): ``w`` is
    ``V``. ``w``, ``x``, ``x2`` (d,) -> (d,): the arguments ``x`` and ``x2`` are the feature
    vectors :math:`\boldsymbol\phi(x)` and :math:`\boldsymbol\phi(x')`, not states.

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
              \hat v(x', \mathbf{w}) - \hat v(x, \mathbf{w})\right] \boldsymbol\phi(x)

    after every transition (:func:`semi_gradient_td0_update`); no bootstrapping from a
    terminal :math:`x'`. Prediction only: the trajectories do not depend on ``w``, so they can be
    recorded first (:func:`rl101.td.collect_episodes`,
    :func:`rl101.envs.approx.walk1000_transitions`).

    Parameters
    ----------
    transitions : Transitions or list of episodes
    features : feature map or ndarray (S, d)
        ``phi(x)``; a matrix is indexed by integer states.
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
    r"""The return :math:`\zeta_t` of every row, computed backwards inside each episode
    (:func:`rl101._units.returns_to_go` with the episode ends; a truncated episode's last row
    has return ``r``: nothing is bootstrapped)."""
    return returns_to_go(batch.r, gamma, end=batch.end)


def gradient_mc(transitions, features, *, gamma: float, alpha: float, w0=None) -> np.ndarray:
    r"""Gradient Monte Carlo evaluation: regress :math:`\hat v(x_t)` on the returns.

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[\zeta_t - \hat v(x_t,
              \mathbf{w})\right] \nabla \hat v(x_t, \mathbf{w}),
              \qquad \nabla \hat v = \boldsymbol\phi(x_t)

    for :math:`t = 0, 1, \dots` of every episode, after the episode (the target
    :math:`\zeta_t` does not depend on ``w``: a true gradient method, converging to the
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

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \left[\zeta_\tau^{(n)} -
              \hat v(x_\tau, \mathbf{w})\right] \boldsymbol\phi(x_\tau), \qquad
              \zeta_\tau^{(n)} = \sum_{i=\tau}^{h-1} \gamma^{i-\tau} r_i
              + \gamma^{h-\tau}\, \hat v(x_h, \mathbf{w}),\ h = \min(\tau + n, T)

    for :math:`\tau = 0, \dots, T-1` of each episode (:math:`r_i` is the reward of step
    :math:`i`, S&B's :math:`R_{i+1}`); the bootstrap term is dropped when :math:`x_h` is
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

    .. math:: \mathbf{A} = \sum_i \rho_i\, \boldsymbol\phi_i (\boldsymbol\phi_i - \gamma
              \boldsymbol\phi'_i)^\top + \epsilon \mathbf{I}, \qquad
              \mathbf{b} = \sum_i \rho_i\, r_i \boldsymbol\phi_i, \qquad
              \mathbf{w}_{TD} = \mathbf{A}^{-1} \mathbf{b}

    with :math:`\boldsymbol\phi'_i = 0` when :math:`x'_i` is terminal, :math:`\rho_i` the optional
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
    :math:`\|u\|_\mu^2 = \sum_x \mu(x) u(x)^2`; the RL 101 deck's "projection step" of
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

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \rho_t \delta_t \boldsymbol\phi_t,
              \qquad \delta_t = r_t + \gamma \mathbf{w}^\top \boldsymbol\phi_{t+1}
              - \mathbf{w}^\top \boldsymbol\phi_t, \qquad \rho_t = \frac{\pi(a_t|x_t)}{b(a_t|x_t)}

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

    .. math:: \mathbf{w} \leftarrow \mathbf{w} + \alpha \rho_t \left(\delta_t \boldsymbol\phi_t
              - \gamma \boldsymbol\phi_{t+1} \boldsymbol\phi_t^\top \mathbf{v}\right), \qquad
              \mathbf{v} \leftarrow \mathbf{v} + \alpha_v \rho_t
              \left(\delta_t - \mathbf{v}^\top \boldsymbol\phi_t\right) \boldsymbol\phi_t

    a stochastic gradient descent on the projected Bellman error, with :math:`\mathbf{v}`
    (second step size :math:`\alpha_v`, the argument ``beta``; S&B's :math:`\beta`)
    estimating :math:`\mathbb{E}[\boldsymbol\phi \boldsymbol\phi^\top]^{-1}
    \mathbb{E}[\rho \delta \boldsymbol\phi]`. On Baird's counterexample (``alpha = 0.005``,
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
