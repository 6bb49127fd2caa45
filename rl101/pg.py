r"""Policy gradients: softmax policies, REINFORCE (with and without a baseline), the exact
policy gradient of a small MDP, and two gradient-free policy searches.

Search the policy directly instead of a value function (the Lecture 13 deck: "often the
feature-based policies that work well aren't the ones that approximate V / Q best"). The
pieces, each a small unit that the tests and the exercises check on its own:

* :func:`log_softmax`, :func:`softmax` -- the softmax in action preferences, computed without
  overflow (logits of :math:`\pm 1000` are fine);
* :func:`softmax_linear` and :func:`grad_log_softmax_linear` -- the policy
  :math:`\pi(a \mid x) \propto e^{\theta^\top \phi(x, a)}` and its eligibility vector
  :math:`\nabla \log \pi` (Sutton & Barto, equation 13.9);
* :func:`returns_to_go`, :func:`episode_gradient`, :func:`reinforce_update` -- REINFORCE on
  one episode (Williams, 1992), with :math:`\gamma^t` and returns-to-go, pure numpy;
* :func:`reinforce_loss`, :func:`value_loss`, :func:`entropy` -- the same in torch, as a loss
  to minimise, with a detached baseline and an entropy bonus :math:`-\beta H`
  (``value_loss``, the mean squared error of the learned baseline, is the critic loss of
  :mod:`rl101.ac` too: :func:`rl101._deep.value_loss`);
* :func:`expected_return`, :func:`exact_gradient` -- :math:`J(\theta)` and
  :math:`\nabla J(\theta)` of a finite MDP by chapter 2's linear solve (the policy-gradient
  theorem made exact);
* :func:`reinforce_linear` (a gymnasium env, one run) and :func:`reinforce_linear_runs`
  (an MDP, many runs at once) -- softmax-linear REINFORCE, Sutton & Barto's figures 13.1 and
  13.2 on the short corridor (:mod:`rl101.envs.corridor`);
* :func:`reinforce` -- REINFORCE with an MLP policy and an optional learned baseline on any
  gymnasium env with discrete actions (CartPole), returning :class:`Trained`;
* :func:`nudge_search` (the Lecture 13 deck's "simplest policy search") and
  :func:`cross_entropy_method` (an evolutionary method, the SCOOL deck's "other types of
  optimization algorithm"), with :func:`linear_policy_return` to score a linear CartPole
  policy.

Conventions (the design notes' deep-RL rules): CPU, small networks (the MLP of
:class:`rl101.dqn.QNetwork`), one torch thread while training; every random number comes
from ``rng`` (networks from a ``torch.Generator`` seeded from it, actions sampled with
``rng``); ``terminated`` ends the return, ``truncated`` (a time limit) does not: with a
learned baseline the return of a truncated episode is completed by :math:`\hat v(x_T)`.

References: Williams (1992); Sutton, McAllester, Singh & Mansour (2000); Sutton & Barto
(2018), chapter 13 (sections 13.1-13.4, example 13.1, figures 13.1 and 13.2); Rubinstein
(1999) and Szita & Lőrincz (2006) for the cross-entropy method; Mnih et al. (2016) for the
entropy bonus; the SCOOL deck (REINFORCE with :math:`\gamma^t`, the loss
:math:`-Q \log \pi`, the baseline, the entropy term), the Aguzzi deck (REINFORCE's loop,
pros and limitations) and the Lecture 13 deck (policy search).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from rl101 import _checks
from rl101._deep import (
    HISTORY_DTYPE,
    QNetwork,
    Trained,
    check_env,
    observation_encoder,
    sample_categorical,
    torch_generator,
    torch_threads,
    value_loss,
)
from rl101._units import invert_cdf, returns_to_go, sample_index

__all__ = [
    "HISTORY_DTYPE",
    "LinearRun",
    "Search",
    "Trained",
    "cross_entropy_method",
    "entropy",
    "episode_gradient",
    "exact_gradient",
    "expected_return",
    "grad_log_softmax_linear",
    "linear_policy_return",
    "log_softmax",
    "nudge_search",
    "policy_matrix",
    "reinforce",
    "reinforce_linear",
    "reinforce_linear_runs",
    "reinforce_loss",
    "reinforce_update",
    "returns_to_go",
    "softmax",
    "softmax_linear",
    "value_loss",
]


# -------------------------------------------------------------------------------------------
# the softmax policy
# -------------------------------------------------------------------------------------------
def log_softmax(logits, axis: int = -1) -> np.ndarray:
    r"""The log-probabilities of the softmax of ``logits`` along ``axis``, without overflow:

    .. math:: \log \pi(a) = h_a - m - \log \sum_b e^{h_b - m}, \qquad m = \max_b h_b

    Subtracting the largest preference :math:`m` changes nothing mathematically (the softmax
    is invariant to a constant shift) and keeps every exponent :math:`\le 0`, so
    ``log_softmax([1000, 0])`` is ``[0, -1000]`` where the naive
    ``log(exp(h) / exp(h).sum())`` gives ``nan``. Any shape; float64 out.
    """
    h = np.asarray(logits, dtype=float)
    m = np.max(h, axis=axis, keepdims=True)
    if not np.all(np.isfinite(m)):
        raise ValueError("log_softmax needs finite logits")
    z = h - m
    return z - np.log(np.sum(np.exp(z), axis=axis, keepdims=True))


def softmax(logits, axis: int = -1) -> np.ndarray:
    r"""The softmax :math:`\pi(a) = e^{h_a} / \sum_b e^{h_b}` along ``axis`` (stable: the
    exponential of :func:`log_softmax`)."""
    return np.exp(log_softmax(logits, axis=axis))


def _check_phi(theta, phi, *, batched: bool = False) -> tuple[np.ndarray, np.ndarray]:
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if not batched and theta.ndim != 1:
        raise ValueError(f"theta must be a vector (d,); got shape {theta.shape}")
    if batched and theta.ndim < 1:
        raise ValueError(f"theta must have shape (d,) or (..., d); got shape {theta.shape}")
    if phi.ndim < 2 or phi.shape[-1] != theta.shape[-1]:
        raise ValueError(f"phi must have shape (..., A, d) with d = {theta.shape[-1]}; "
                         f"got {phi.shape}")
    if batched:
        try:
            np.broadcast_shapes(theta.shape[:-1], phi.shape[:-2])
        except ValueError:
            raise ValueError(f"theta's batch shape {theta.shape[:-1]} does not broadcast "
                             f"against phi's {phi.shape[:-2]} (theta (..., d), phi "
                             f"(..., A, d))") from None
    return theta, phi


def softmax_linear(theta, phi) -> np.ndarray:
    r"""The softmax-linear policy (Sutton & Barto, equations 13.2-13.3):

    .. math:: \pi(a \mid x, \theta) = \frac{e^{\theta^\top \phi(x, a)}}
              {\sum_b e^{\theta^\top \phi(x, b)}}

    ``theta`` (d,), ``phi`` (..., A, d) the features of every action (of one state, or of
    many: (S, A, d), (T, A, d)) -> probabilities (..., A). Tabular softmax is the case of
    one-hot features :math:`\phi(x, a) = e_{(x, a)}`.
    """
    theta, phi = _check_phi(theta, phi)
    return softmax(phi @ theta)


def policy_matrix(theta, phi) -> np.ndarray:
    """The (S, A) policy matrix of the softmax-linear policy for ``phi`` (S, A, d) (the form
    :func:`rl101.dp.policy_evaluation` reads)."""
    return softmax_linear(theta, phi)


def grad_log_softmax_linear(theta, phi, action) -> np.ndarray:
    r"""The eligibility vector of the softmax-linear policy (Sutton & Barto, equation 13.9):

    .. math:: \nabla_\theta \log \pi(a \mid x, \theta) = \phi(x, a) - \sum_b \pi(b \mid x,
              \theta)\, \phi(x, b)

    the features of the action taken minus their average under the policy -- so its
    expectation under :math:`\pi` is exactly zero, which is why a baseline does not bias
    REINFORCE. ``theta`` (d,) or a batch (..., d) (one parameter vector per run, say),
    broadcast against ``phi`` (..., A, d); ``action`` int or ints of the broadcast batch shape
    (...,) -> (..., d). With ``theta`` (R, d), ``phi`` (A, d) and ``action`` (R,), row ``r``
    is exactly ``grad_log_softmax_linear(theta[r], phi, action[r])``.
    """
    theta, phi = _check_phi(theta, phi, batched=True)
    batch = np.broadcast_shapes(theta.shape[:-1], phi.shape[:-2])
    phi = np.broadcast_to(phi, batch + phi.shape[-2:])
    pi = softmax(np.einsum("...ad,...d->...a", phi, theta))   # (..., A)
    mean = np.einsum("...a,...ad->...d", pi, phi)      # E_pi[phi]
    a = np.asarray(action)
    if a.shape != batch:
        raise ValueError(f"action must have shape {batch}; got {a.shape}")
    if not np.issubdtype(a.dtype, np.integer) or np.any((a < 0) | (a >= phi.shape[-2])):
        raise ValueError(f"actions must be integers in 0..{phi.shape[-2] - 1}")
    taken = np.take_along_axis(phi, a[..., None, None].astype(np.intp), axis=-2)[..., 0, :]
    return taken - mean


# -------------------------------------------------------------------------------------------
# REINFORCE on one episode (numpy, pure)
# -------------------------------------------------------------------------------------------
def _check_episode(phi, actions, rewards) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    phi = np.asarray(phi, dtype=float)
    actions = np.asarray(actions)
    rewards = np.asarray(rewards, dtype=float)
    T = len(rewards)
    if rewards.ndim != 1 or actions.shape != (T,) or phi.ndim != 3 or phi.shape[0] != T:
        raise ValueError(f"an episode of T steps needs phi (T, A, d), actions (T,) and "
                         f"rewards (T,); got {phi.shape}, {actions.shape}, {rewards.shape}")
    return phi, actions, rewards


def episode_gradient(theta, phi, actions, rewards, *, gamma: float, baseline=0.0,
                     gamma_t: bool = True) -> np.ndarray:
    r"""REINFORCE's estimate of :math:`\nabla J(\theta)` from one episode (Sutton & Barto,
    section 13.3-13.4; the SCOOL deck's loop):

    .. math:: \hat g = \sum_{t=0}^{T-1} \gamma^t\, (\zeta_t - b(x_t))\,
              \nabla_\theta \log \pi(a_t \mid x_t, \theta)

    with :math:`\zeta_t` the return-to-go (:func:`returns_to_go`) and :math:`b` a baseline
    (a number or (T,) values; 0: plain REINFORCE). Its expectation over episodes drawn with
    :math:`\pi_\theta` from the start distribution is the exact gradient of
    :math:`J(\theta) = \mathbb E[\zeta_0]` (:func:`exact_gradient`), whatever :math:`b`, as
    long as :math:`b` does not depend on :math:`a_t`. ``gamma_t=False`` drops the
    :math:`\gamma^t` (what most deep-RL code does: then it is not the gradient of
    :math:`J` when :math:`\gamma < 1`).

    ``theta`` (d,), ``phi`` (T, A, d) the features of every action at each visited state,
    ``actions`` (T,), ``rewards`` (T,) -> (d,).
    """
    theta = np.asarray(theta, dtype=float)
    phi, actions, rewards = _check_episode(phi, actions, rewards)
    gamma = _checks.check_gamma(gamma, "episode_gradient")
    T = len(rewards)
    G = returns_to_go(rewards, gamma)
    b = np.broadcast_to(np.asarray(baseline, dtype=float), (T,))
    weight = (gamma ** np.arange(T) if gamma_t else np.ones(T)) * (G - b)
    if T == 0:
        return np.zeros_like(theta)
    return weight @ grad_log_softmax_linear(theta, phi, actions.astype(np.intp))


def reinforce_update(theta, phi, actions, rewards, *, alpha: float, gamma: float,
                     baseline=0.0, gamma_t: bool = True) -> np.ndarray:
    r"""One REINFORCE update after one episode, returned as a new vector:

    .. math:: \theta \leftarrow \theta + \alpha \sum_{t=0}^{T-1} \gamma^t (\zeta_t - b_t)\,
              \nabla_\theta \log \pi(a_t \mid x_t, \theta)

    (the gradient of :func:`episode_gradient`, all terms at the episode's :math:`\theta`;
    Sutton & Barto's box applies the T terms one after the other, which differs by
    :math:`O(\alpha^2)`). Worked example: ``theta = 0`` (uniform over two actions), the
    corridor's features, one step taking ``right`` with reward -1: the eligibility is
    ``(0.5, -0.5)`` and with ``alpha = 0.1`` the update is ``(-0.05, 0.05)`` -- a -1 makes the
    action taken less likely. Shapes as :func:`episode_gradient`; ``theta`` is not modified.
    """
    alpha = _checks.check_positive(alpha, "alpha", "reinforce_update")
    theta = np.asarray(theta, dtype=float)
    return theta + alpha * episode_gradient(theta, phi, actions, rewards, gamma=gamma,
                                            baseline=baseline, gamma_t=gamma_t)


# -------------------------------------------------------------------------------------------
# the exact gradient of a finite MDP
# -------------------------------------------------------------------------------------------
def _check_mdp_phi(mdp, theta, phi):
    _checks.check_mdp(mdp, "exact_gradient")
    theta, phi = _check_phi(theta, phi)
    S, A = mdp.shape
    if phi.shape[:2] != (S, A) or phi.ndim != 3:
        raise ValueError(f"phi must have shape ({S}, {A}, d); got {phi.shape}")
    return theta, phi


def expected_return(mdp, theta, phi) -> float:
    r""":math:`J(\theta) = \sum_x \mu_0(x)\, V^{\pi_\theta}(x)` for the softmax-linear policy
    on ``mdp`` (``mdp.initial`` is :math:`\mu_0`), by :func:`rl101.dp.policy_evaluation`
    (the linear solve). ``phi`` (S, A, d)."""
    from rl101 import dp

    theta, phi = _check_mdp_phi(mdp, theta, phi)
    V = dp.policy_evaluation(mdp, softmax_linear(theta, phi))
    return float(np.asarray(mdp.initial) @ V)


def exact_gradient(mdp, theta, phi) -> np.ndarray:
    r"""The exact policy gradient of a finite MDP (the policy-gradient theorem, Sutton &
    Barto, section 13.2, with discounting):

    .. math:: \nabla J(\theta) = \sum_x d^\pi(x) \sum_a \pi(a \mid x)\, Q^\pi(x, a)\,
              \nabla_\theta \log \pi(a \mid x), \qquad
              d^\pi = \mu_0^\top (I - \gamma P^\pi)^{-1}

    where :math:`d^\pi(x) = \sum_t \gamma^t \Pr(x_t = x)` is the discounted visit count
    (over non-terminal states) and :math:`Q^\pi` comes from chapter 2's linear solve
    (:func:`rl101.dp.policy_evaluation`, :func:`rl101.dp.q_from_v`). This is what
    :func:`episode_gradient` estimates without bias. ``phi`` (S, A, d) -> (d,).
    """
    from rl101 import dp

    theta, phi = _check_mdp_phi(mdp, theta, phi)
    S, A = mdp.shape
    pi = softmax_linear(theta, phi)
    V = dp.policy_evaluation(mdp, pi)
    Q = dp.q_from_v(mdp, V)
    live = ~np.asarray(mdp.terminal)
    P_pi = np.einsum("sa,sat->st", pi, mdp.dense_P())[np.ix_(live, live)]
    mu = np.asarray(mdp.initial, dtype=float)[live]
    d = np.zeros(S)
    d[live] = np.linalg.solve((np.eye(int(live.sum())) - mdp.gamma * P_pi).T, mu)
    elig = grad_log_softmax_linear(theta, np.broadcast_to(phi[:, None], (S, A, A, phi.shape[2])),
                                   np.broadcast_to(np.arange(A), (S, A)))   # (S, A, d)
    return np.einsum("s,sa,sa,sad->d", d, pi, Q, elig)


# -------------------------------------------------------------------------------------------
# softmax-linear REINFORCE: one run on a gymnasium env, many runs on an MDP
# -------------------------------------------------------------------------------------------
class LinearRun(NamedTuple):
    """What :func:`reinforce_linear` returns: ``theta`` (n_episodes + 1, d) the parameters
    before each episode and after the last; ``returns`` (n_episodes,) undiscounted returns;
    ``lengths`` (n_episodes,) ints; ``w`` (n_episodes + 1,) the constant baseline's weight
    (zeros without a baseline)."""

    theta: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    w: np.ndarray


def _features_of(features, A: int) -> Callable[[Any], np.ndarray]:
    if callable(features):
        return lambda obs: np.asarray(features(obs), dtype=float)
    f = np.asarray(features, dtype=float)
    if f.ndim == 2 and f.shape[0] == A:
        return lambda obs: f
    if f.ndim == 3 and f.shape[1] == A:
        return lambda obs: f[int(obs)]
    raise ValueError(f"features must be a callable obs -> (A, d), an (A, d) array or an "
                     f"(S, A, d) array with A = {A}; got shape {f.shape}")


def reinforce_linear(env: gym.Env, features, *, n_episodes: int, rng: np.random.Generator,
                     alpha: float, gamma: float = 1.0, theta0=None,
                     baseline_alpha: float | None = None, gamma_t: bool = True,
                     max_steps: int = 10_000) -> LinearRun:
    r"""REINFORCE (Monte-Carlo policy gradient) with a softmax-linear policy on ``env``,
    one update per episode (:func:`reinforce_update`); Sutton & Barto, section 13.3.

    With ``baseline_alpha`` the baseline is a learned constant :math:`w` (Sutton & Barto's
    figure 13.2 uses :math:`\hat v(x, w) = w`), updated in their order: at step t,
    :math:`\delta_t = \zeta_t - w`, then :math:`w \leftarrow w + \alpha_w \delta_t`; the
    policy's update uses the :math:`\delta_t`.

    ``features``: a callable obs -> (A, d), an (A, d) array (the same in every state, as the
    short corridor's :data:`~rl101.envs.corridor.CORRIDOR_FEATURES`) or an (S, A, d) array
    for a ``Discrete`` observation. Actions are sampled with ``rng``; the first reset is
    seeded from it. ``max_steps`` cuts an episode that runs too long (it is then updated
    with what it has).
    """
    rng = _checks.check_rng(rng, "reinforce_linear")
    n = _checks.check_positive_int(n_episodes, "n_episodes", "reinforce_linear")
    A = _checks.check_discrete_space(env.action_space, "action", "reinforce_linear")
    feat = _features_of(features, A)
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    d = feat(obs).shape[-1]
    theta = np.zeros(d) if theta0 is None else np.array(theta0, dtype=float)
    w = 0.0
    thetas, ws = [theta.copy()], [w]
    rets, lens = np.zeros(n), np.zeros(n, dtype=np.int64)
    for k in range(n):
        if k:
            obs, _ = env.reset()
        phis, acts, rews = [], [], []
        for _ in range(max_steps):
            f = feat(obs)
            p = softmax(f @ theta)
            a = sample_index(p, rng)
            obs, r, term, trunc, _ = env.step(a)
            phis.append(f)
            acts.append(a)
            rews.append(float(r))
            if term or trunc:
                break
        rets[k], lens[k] = sum(rews), len(rews)
        phi, act, rew = np.array(phis), np.array(acts), np.array(rews)
        if baseline_alpha is None:
            theta = reinforce_update(theta, phi, act, rew, alpha=alpha, gamma=gamma,
                                     gamma_t=gamma_t)
        else:
            # Sutton & Barto's order: at each step delta = G_t - w, then w moves by alpha_w delta
            G = returns_to_go(rew, gamma)
            b = np.zeros(len(G))
            for t in range(len(G)):
                b[t] = w
                w = w + float(baseline_alpha) * (G[t] - w)
            theta = reinforce_update(theta, phi, act, rew, alpha=alpha, gamma=gamma,
                                     baseline=b, gamma_t=gamma_t)
        thetas.append(theta.copy())
        ws.append(w)
    return LinearRun(np.array(thetas), rets, lens, np.array(ws))


def reinforce_linear_runs(mdp, phi, *, n_runs: int, n_episodes: int,
                          rng: np.random.Generator, alpha: float, theta0=None,
                          baseline_alpha: float | None = None, gamma_t: bool = True,
                          max_steps: int = 1000) -> LinearRun:
    r"""Many independent runs of :func:`reinforce_linear` at once on a finite MDP (vectorised
    over runs: each run plays its k-th episode in the same loop), for learning curves such as
    Sutton & Barto's figure 13.2 (100 runs of 1,000 episodes on the short corridor).

    ``phi`` (S, A, d). Episodes start from ``mdp.initial``. Returns a :class:`LinearRun` whose
    arrays have a leading run axis: ``theta`` (n_runs, n_episodes + 1, d), ``returns`` and
    ``lengths`` (n_runs, n_episodes), ``w`` (n_runs, n_episodes + 1).
    """
    rng = _checks.check_rng(rng, "reinforce_linear_runs")
    R_ = _checks.check_positive_int(n_runs, "n_runs")
    E = _checks.check_positive_int(n_episodes, "n_episodes")
    alpha = _checks.check_positive(alpha, "alpha")
    _checks.check_mdp(mdp, "reinforce_linear_runs")
    phi = np.asarray(phi, dtype=float)
    S, A = mdp.shape
    if phi.shape[:2] != (S, A) or phi.ndim != 3:
        raise ValueError(f"phi must have shape ({S}, {A}, d); got {phi.shape}")
    d, gamma = phi.shape[2], mdp.gamma
    P, Rw = mdp.dense_P(), mdp.dense_R()
    cdf = np.cumsum(P, axis=2)
    terminal = np.asarray(mdp.terminal)
    init_cdf = np.cumsum(mdp.initial)
    theta = np.zeros((R_, d)) if theta0 is None else np.tile(np.asarray(theta0, float), (R_, 1))
    w = np.zeros(R_)
    thetas, ws = [theta.copy()], [w.copy()]
    rets, lens = np.zeros((R_, E)), np.zeros((R_, E), dtype=np.int64)
    runs = np.arange(R_)
    disc = gamma ** np.arange(max_steps) if gamma_t else np.ones(max_steps)
    for k in range(E):
        # theta is fixed during an episode: the policy and E_pi[phi] of every state, once
        pi_all = softmax(np.einsum("sad,rd->rsa", phi, theta))          # (R, S, A)
        pi_cdf = np.cumsum(pi_all, axis=2)
        mean_phi = np.einsum("rsa,sad->rsd", pi_all, phi)                # (R, S, d)
        x = np.minimum(np.searchsorted(init_cdf, rng.random(R_), side="right"), S - 1)
        alive = ~terminal[x]
        elig, rew = [], []
        while alive.any() and len(rew) < max_steps:
            a = invert_cdf(pi_cdf[runs, x], rng.random((R_, 1)))
            x2 = invert_cdf(cdf[x, a], rng.random((R_, 1)))
            elig.append((phi[x, a] - mean_phi[runs, x]) * alive[:, None])
            rew.append(Rw[x, a, x2] * alive)
            lens[:, k] += alive
            x = np.where(alive, x2, x)
            alive = alive & ~terminal[x]
        T = len(rew)
        rew, elig = np.array(rew).reshape(T, R_), np.array(elig).reshape(T, R_, d)
        G = returns_to_go(rew, gamma) if T else np.zeros((0, R_))  # (T, R), backwards
        rets[:, k] = rew.sum(axis=0)
        mask = np.arange(T)[:, None] < lens[:, k][None, :]
        if baseline_alpha is None:
            delta = G * mask
        else:                                   # Sutton & Barto's order: w moves every step
            delta = np.zeros((T, R_))
            for t in range(T):
                delta[t] = (G[t] - w) * mask[t]
                w = w + float(baseline_alpha) * delta[t]
        theta = theta + alpha * np.einsum("t,tr,trd->rd", disc[:T], delta, elig)
        thetas.append(theta.copy())
        ws.append(w.copy())
    return LinearRun(np.stack(thetas, axis=1), rets, lens, np.stack(ws, axis=1))


# -------------------------------------------------------------------------------------------
# REINFORCE in torch: the losses
# -------------------------------------------------------------------------------------------
def entropy(logits: torch.Tensor) -> torch.Tensor:
    r"""The entropy :math:`H(\pi(\cdot \mid x)) = -\sum_a \pi(a) \log \pi(a)` of the softmax
    of ``logits`` (..., A) -> (...,), computed from ``log_softmax`` (no ``0 log 0`` NaN)."""
    logp = torch.log_softmax(logits, dim=-1)
    return -(logp.exp() * logp).sum(dim=-1)


def reinforce_loss(logits: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor, *,
                   baseline: torch.Tensor | float | None = None, gamma: float = 1.0,
                   gamma_t: bool = True, beta: float = 0.0) -> torch.Tensor:
    r"""The REINFORCE loss of one episode, to **minimise** (the SCOOL deck's
    :math:`\mathcal L(\theta) = -Q \log \pi^\theta`, with a baseline and an entropy bonus):

    .. math:: \mathcal L(\theta) = \frac1T \sum_{t=0}^{T-1} \Bigl[ -\gamma^t\,
              \bigl(\zeta_t - \mathrm{sg}[b(x_t)]\bigr) \log \pi_\theta(a_t \mid x_t)
              \;-\; \beta\, H(\pi_\theta(\cdot \mid x_t)) \Bigr]

    Its gradient is minus :func:`episode_gradient` (divided by T) plus the entropy term.
    Three signs to get right: the minus in front of the log-probability (gradient *ascent* on
    :math:`J`), the baseline under ``sg`` (detached: the policy's loss must not train the
    critic, nor push the baseline), and :math:`-\beta H` (the SCOOL deck writes
    :math:`+\lambda H`, which *minimises* the entropy and hastens the collapse to a
    deterministic policy that the term is there to prevent).

    ``logits`` (T, A) with gradient, ``actions`` (T,) ints, ``returns`` (T,) the
    returns-to-go, ``baseline`` (T,) or a number or None -> a scalar tensor.
    """
    gamma = _checks.check_gamma(gamma, "reinforce_loss")
    logp_all = torch.log_softmax(logits, dim=-1)
    actions = torch.as_tensor(actions, dtype=torch.int64)
    logp = logp_all.gather(-1, actions[:, None])[:, 0]
    G = torch.as_tensor(returns, dtype=logits.dtype)
    if baseline is not None:
        G = G - torch.as_tensor(baseline, dtype=logits.dtype).detach()
    T = logits.shape[0]
    if gamma_t:
        G = G * gamma ** torch.arange(T, dtype=logits.dtype)
    loss = -(G * logp)
    if beta:
        loss = loss - float(beta) * entropy(logits)
    return loss.mean()


# -------------------------------------------------------------------------------------------
# REINFORCE with an MLP policy (and a learned baseline)
# -------------------------------------------------------------------------------------------
def reinforce(
    env: gym.Env,
    *,
    n_episodes: int,
    rng: np.random.Generator,
    baseline: bool = True,
    gamma: float = 0.99,
    gamma_t: bool = False,
    hidden: int | tuple[int, int] = 64,
    lr: float = 1e-3,
    lr_value: float = 3e-3,
    beta: float = 0.0,
    max_steps: int | None = None,
    bootstrap_truncated: bool = True,
    threads: int | None = 1,
    progress: bool = False,
    callback: Callable[[int, Trained], Any] | None = None,
) -> Trained:
    r"""REINFORCE (Williams, 1992) with an MLP softmax policy, one Adam step per episode;
    with ``baseline=True`` also a learned state-value baseline :math:`\hat v(x; w)`
    (Sutton & Barto, section 13.4).

    Per episode :math:`x_0, a_0, r_0, \dots, x_T`: the returns-to-go
    :math:`\zeta_t = r_t + \gamma \zeta_{t+1}` (backwards), then one step on
    :func:`reinforce_loss` (baseline detached, entropy bonus :math:`-\beta H`) and, with a
    baseline, one step on :func:`value_loss`. When the episode was **truncated** (a time
    limit, CartPole's 500 steps) and there is a baseline, the return is completed with
    :math:`\hat v(x_T)` (``bootstrap_truncated``): stopping at a time limit is not a terminal
    state.

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions; ``Box`` or ``Discrete`` observations (one-hot encoded).
    n_episodes : int
        Number of training episodes.
    rng : numpy.random.Generator
        The only source of randomness (network initialisation through a ``torch.Generator``
        seeded from it, actions, the first ``env.reset`` seed).
    baseline : bool
        Learn :math:`\hat v` and use :math:`\zeta_t - \hat v(x_t)` in place of
        :math:`\zeta_t`.
    gamma : float
        Discount factor in [0, 1].
    gamma_t : bool
        Weight step t by :math:`\gamma^t` (Sutton & Barto's and the SCOOL deck's form, the true
        gradient of :math:`J`). Off by default for long episodes: with :math:`\gamma = 0.99`,
        step 300 of a CartPole episode would weigh 0.05 and the policy would learn little
        about the states that matter late. Most implementations drop it (Thomas, 2014).
    hidden : int or (int, int)
        Widths of the two hidden layers of both networks (:class:`rl101.dqn.QNetwork`).
    lr, lr_value : float
        Adam's learning rates for the policy and the baseline.
    beta : float
        Entropy bonus weight :math:`\beta \ge 0`.
    max_steps : int, optional
        Stop after this many environment steps in all (the episode running then is dropped).
    bootstrap_truncated : bool
        See above.
    threads : int, optional
        ``torch.set_num_threads`` while training (restored afterwards; None: unchanged).
    progress : bool
        A tqdm progress bar over episodes.
    callback : callable, optional
        ``callback(episode, trained)`` after every episode; what it returns is recorded in
        ``info["evaluations"]`` (when not None); returning ``StopIteration`` stops training.

    Returns
    -------
    Trained
    """
    rng = _checks.check_rng(rng, "reinforce")
    check_env(env, "reinforce", discrete=True)
    n_actions = int(env.action_space.n)
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes", "reinforce")
    gamma = _checks.check_gamma(gamma, "reinforce")
    lr = _checks.check_positive(lr, "lr", "reinforce")
    lr_value = _checks.check_positive(lr_value, "lr_value", "reinforce")
    beta = _checks.check_number(beta, "beta", "reinforce")
    if beta < 0:
        raise ValueError(f"reinforce: beta must be non-negative; got {beta}")
    budget = None if max_steps is None else _checks.check_positive_int(max_steps, "max_steps",
                                                                        "reinforce")
    _checks.check_callable(callback, "callback", "reinforce")
    encode, obs_dim = observation_encoder(env.observation_space)

    with torch_threads(threads):
        gen = torch_generator(rng)
        policy_net = QNetwork(obs_dim, n_actions, hidden, generator=gen)
        value_net = QNetwork(obs_dim, 1, hidden, generator=gen) if baseline else None
        opt = torch.optim.Adam(policy_net.parameters(), lr=lr)
        opt_v = torch.optim.Adam(value_net.parameters(), lr=lr_value) if baseline else None
        history, evaluations, losses = [], [], []
        start = time.perf_counter()
        step = 0

        def snapshot() -> Trained:
            info = {"steps": step, "episodes": len(history), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start}
            return Trained({"policy_net": policy_net, "value_net": value_net},
                           np.array(history, dtype=HISTORY_DTYPE), np.array(losses), encode,
                           info, kind="logits")

        episodes = range(n_episodes)
        if progress:
            from tqdm.auto import tqdm
            episodes = tqdm(episodes, desc="reinforce", unit="episode", leave=False)
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        for k in episodes:
            if k:
                obs, _ = env.reset()
            # -- play one episode with pi_theta (no gradient while acting) ------------------
            xs, acts, rews = [], [], []
            terminated = truncated = False
            while not (terminated or truncated):
                x = encode(obs)
                with torch.no_grad():
                    a = int(sample_categorical(policy_net(torch.from_numpy(x)[None]), rng)[0])
                obs, r, terminated, truncated, _ = env.step(a)
                xs.append(x)
                acts.append(a)
                rews.append(float(r))
                step += 1
                if budget is not None and step >= budget:
                    break
            if not (terminated or truncated):       # the step budget ran out mid-episode
                break
            history.append((sum(rews), len(rews), bool(terminated), step))
            # -- the returns-to-go, completed by v(x_T) after a time limit -----------------
            X = torch.from_numpy(np.stack(xs))
            last = 0.0
            if truncated and not terminated and baseline and bootstrap_truncated:
                with torch.no_grad():
                    last = float(value_net(torch.from_numpy(encode(obs)))[0])
            G = torch.from_numpy(returns_to_go(rews, gamma, last_value=last)).float()
            # -- one policy step on the REINFORCE loss, one baseline step ---------------------
            if baseline:
                v = value_net(X)[:, 0]
                opt_v.zero_grad()
                value_loss(v, G).backward()
                opt_v.step()
                b = v.detach()
            else:
                b = None
            loss = reinforce_loss(policy_net(X), torch.tensor(acts), G, baseline=b,
                                  gamma=gamma, gamma_t=gamma_t, beta=beta)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            if callback is not None:
                out = callback(k + 1, snapshot())
                if out is not None:
                    evaluations.append((k + 1, out))
                if out is StopIteration:
                    break
        return snapshot()


# -------------------------------------------------------------------------------------------
# policy search without gradients
# -------------------------------------------------------------------------------------------
class Search(NamedTuple):
    """What :func:`nudge_search` and :func:`cross_entropy_method` return: ``theta`` (d,) the
    best parameters found; ``score`` its score; ``history`` (n_iters + 1,) the score of the
    current parameters (the mean of the search distribution for the cross-entropy method)
    after each iteration; ``evaluations`` the number of calls to ``evaluate``."""

    theta: np.ndarray
    score: float
    history: np.ndarray
    evaluations: int


def nudge_search(evaluate: Callable[[np.ndarray], float], theta0, *, step: float = 0.5,
                 n_iters: int = 10, shrink: float = 0.5) -> Search:
    r"""The Lecture 13 deck's "simplest policy search": nudge each weight up and down and keep
    the change if the policy is better than before.

    One iteration visits the weights in turn; for weight :math:`i` it scores
    :math:`\theta \pm \delta e_i` and moves to the better one if it beats the current score.
    When no nudge helps during a whole iteration, :math:`\delta \leftarrow`
    ``shrink`` :math:`\delta`. ``evaluate(theta) -> float`` is the (estimated) return; each
    iteration costs :math:`2d` evaluations -- the deck's problems: "how do we tell the policy
    got better?" (noisy estimates: give ``evaluate`` fixed seeds), "need to run many sample
    episodes", "impractical with a lot of features".
    """
    _checks.check_callable(evaluate, "evaluate", "nudge_search", optional=False)
    theta = np.array(theta0, dtype=float)
    n_iters = _checks.check_positive_int(n_iters, "n_iters")
    delta = _checks.check_positive(step, "step")
    score = float(evaluate(theta))
    count, hist = 1, [score]
    for _ in range(n_iters):
        improved = False
        for i in range(len(theta)):
            for sign in (1.0, -1.0):
                cand = theta.copy()
                cand[i] += sign * delta
                s = float(evaluate(cand))
                count += 1
                if s > score:
                    theta, score, improved = cand, s, True
                    break
        if not improved:
            delta *= float(shrink)
        hist.append(score)
    return Search(theta, score, np.array(hist), count)


def cross_entropy_method(evaluate: Callable[[np.ndarray], float], mean0, *,
                         rng: np.random.Generator, sigma0: float = 1.0, n_iters: int = 10,
                         population: int = 25, elite_frac: float = 0.2,
                         extra_std: float = 0.0) -> Search:
    r"""The cross-entropy method (Rubinstein, 1999; Szita & Lőrincz, 2006), an evolutionary
    policy search:

    sample a population :math:`\theta_i \sim \mathcal N(\mu, \mathrm{diag}\,\sigma^2)`,
    score each, and refit :math:`\mu, \sigma` to the best ``elite_frac`` of them (plus
    ``extra_std`` of noise, which keeps :math:`\sigma` from collapsing too early). No
    gradient, no value function: only returns. ``history`` holds the score of the mean
    :math:`\mu` after each iteration.
    """
    rng = _checks.check_rng(rng, "cross_entropy_method")
    _checks.check_callable(evaluate, "evaluate", "cross_entropy_method", optional=False)
    mu = np.array(mean0, dtype=float)
    sigma = np.full_like(mu, _checks.check_positive(sigma0, "sigma0"))
    n_iters = _checks.check_positive_int(n_iters, "n_iters")
    n = _checks.check_positive_int(population, "population")
    n_elite = max(1, int(round(_checks.check_unit(elite_frac, "elite_frac") * n)))
    best, best_score = mu.copy(), float(evaluate(mu))
    count, hist = 1, [best_score]
    for _ in range(n_iters):
        pop = mu + sigma * rng.standard_normal((n, len(mu)))
        scores = np.array([float(evaluate(th)) for th in pop])
        count += n
        elite = pop[np.argsort(-scores, kind="stable")[:n_elite]]
        mu = elite.mean(axis=0)
        sigma = elite.std(axis=0) + float(extra_std)
        if scores.max() > best_score:
            best, best_score = pop[int(np.argmax(scores))].copy(), float(scores.max())
        hist.append(float(evaluate(mu)))
        count += 1
    return Search(best, best_score, np.array(hist), count)


def linear_policy_return(theta, *, env_id: str = "CartPole-v1", seeds=(0,),
                         max_steps: int = 500) -> float:
    r"""The mean undiscounted return of the deterministic linear policy
    :math:`a = \mathbb 1[\theta_{:4}^\top x + \theta_4 > 0]` (two actions) on ``env_id``, one
    episode per seed in ``seeds`` (common random numbers: the same seeds for every
    :math:`\theta`, so that two policies are compared on the same start states)."""
    theta = np.asarray(theta, dtype=float)
    env = gym.make(env_id)
    total = 0.0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        for _ in range(max_steps):
            a = int(theta[:-1] @ obs + theta[-1] > 0)
            obs, r, term, trunc, _ = env.step(a)
            total += float(r)
            if term or trunc:
                break
    env.close()
    return total / len(seeds)
