r"""The actor-critics' pure units: TD errors, n-step returns and GAE (numpy), the actor-critic,
PPO-clip and SAC losses and targets (torch); part of :mod:`rl101.ac`.
"""

from __future__ import annotations

import numpy as np
import torch

from rl101 import _checks


# -------------------------------------------------------------------------------------------
# targets and advantages (pure numpy)
# -------------------------------------------------------------------------------------------
def _rollout(*arrays, names):
    out = [np.asarray(a, dtype=float) for a in arrays]
    shape = out[0].shape
    if out[0].ndim == 0:
        raise ValueError(f"{names[0]} must have a time axis, shape (T,) or (T, N); got a scalar")
    for a, n in zip(out, names, strict=True):
        if a.shape != shape:
            raise ValueError(f"{n} has shape {a.shape}; expected {shape} like {names[0]}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{n} contains NaN or infinite values")
    return out


def td_errors(reward, value, next_value, terminated, *, gamma: float) -> np.ndarray:
    r"""The one-step TD errors of a rollout:

    .. math:: \delta_t = r_t + \gamma\,(1 - d_t)\, V(x_{t+1}) - V(x_t)

    with :math:`d_t` = ``terminated[t]``: a terminal :math:`x_{t+1}` is worth 0 (no
    bootstrap); a truncated step (``terminated = 0``) bootstraps from ``next_value[t]``.
    :math:`\delta_t` estimates the advantage :math:`A(x_t, a_t) = Q(x_t, a_t) - V(x_t)`
    (Sutton & Barto, section 13.5). Shapes: all (T,) or (T, N) -> same.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    r, v, nv, d = _rollout(reward, value, next_value, terminated,
                           names=("reward", "value", "next_value", "terminated"))
    return r + gamma * (1.0 - d) * nv - v


def n_step_returns(reward, next_value, terminated, done, *, gamma: float,
                   n: int | None) -> np.ndarray:
    r"""The n-step returns of a rollout (Sutton & Barto, section 7.1):

    .. math:: \zeta_t^{(n)} = \sum_{k=0}^{m-1} \gamma^k r_{t+k}
              + \gamma^{m} (1 - d_{t+m-1})\, V(x_{t+m})

    where :math:`m \le n` stops early at the end of the episode (``done``) or of the rollout;
    the bootstrap :math:`V(x_{t+m})` is ``next_value[t+m-1]``, dropped when that step
    ``terminated`` (kept when it was truncated or when the rollout simply ended).
    ``n=None`` is :math:`n = \infty`: the Monte Carlo return to the end of the episode (still
    bootstrapped at a truncation or at the end of the rollout). ``n=1`` is
    :math:`r_t + \gamma (1-d_t) V(x_{t+1})`. Shapes: all (T,) or (T, N) -> same.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    r, nv, term, dn = _rollout(reward, next_value, terminated, done,
                               names=("reward", "next_value", "terminated", "done"))
    T = r.shape[0]
    n = T if n is None else _checks.check_positive_int(n, "n")
    G = np.zeros_like(r)
    for t in range(T):
        acc = np.zeros(r.shape[1:])
        disc = np.ones(r.shape[1:])
        alive = np.ones(r.shape[1:], dtype=bool)     # this column's sum is still running
        for k in range(min(n, T - t)):
            j = t + k
            acc = acc + alive * disc * r[j]
            last = alive & ((dn[j] > 0) | (k == n - 1) | (j == T - 1))
            # the sum stops at j: bootstrap from V(x_{j+1}) unless x_{j+1} is terminal
            acc = acc + last * disc * gamma * (1.0 - term[j]) * nv[j]
            alive = alive & ~last
            disc = disc * gamma
        G[t] = acc
    return G


def gae(reward, value, next_value, terminated, done, *, gamma: float,
        lam: float) -> np.ndarray:
    r"""Generalized advantage estimation (Schulman et al., 2016), over a rollout:

    .. math:: \hat A_t = \sum_{k \ge 0} (\gamma\lambda)^k \delta_{t+k}, \qquad
              \hat A_t = \delta_t + \gamma\lambda\, (1 - \mathrm{done}_t)\, \hat A_{t+1}

    with :math:`\delta_t` from :func:`td_errors` and the sum cut at the end of each episode
    (``done``: terminated or truncated) and at the end of the rollout. :math:`\lambda = 0`
    gives :math:`\delta_t` (one-step, low variance, biased by :math:`V`); :math:`\lambda = 1`
    gives :math:`\zeta_t - V(x_t)` with :math:`\zeta_t` the Monte Carlo return (unbiased, high
    variance); in general :math:`\hat A_t + V(x_t)` is the :math:`\lambda`-return
    :math:`\zeta_t^\lambda = (1-\lambda)\sum_n \lambda^{n-1} \zeta_t^{(n)}` of chapter 6 (Sutton &
    Barto, section 12.1), the critic's target in PPO. A truncated last step bootstraps
    through :math:`\delta_t`; a terminated one does not.

    Spinning Up's ``finish_path`` computes the same with ``scipy.signal.lfilter``; this is
    the loop written out. Shapes: all (T,) or (T, N) -> (T,) or (T, N).
    """
    lam = _checks.check_unit(lam, "lam")
    delta = td_errors(reward, value, next_value, terminated, gamma=gamma)
    (dn,) = _rollout(done, names=("done",))
    if dn.shape != delta.shape:
        raise ValueError(f"done has shape {dn.shape}; expected {delta.shape} like reward")
    gamma = float(gamma)
    adv = np.zeros_like(delta)
    running = np.zeros(delta.shape[1:])
    # the next lines are GAE-lambda: accumulate backwards, and forget at episode boundaries
    for t in reversed(range(delta.shape[0])):
        running = delta[t] + gamma * lam * (1.0 - dn[t]) * running
        adv[t] = running
    return adv


# -------------------------------------------------------------------------------------------
# losses (torch)
# -------------------------------------------------------------------------------------------
def _t(x, like: torch.Tensor | None = None) -> torch.Tensor:
    dtype = like.dtype if like is not None else torch.float32
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def actor_critic_loss(log_prob: torch.Tensor, value: torch.Tensor, target, *,
                      value_coef: float = 0.5, beta: float = 0.0,
                      entropy: torch.Tensor | None = None) -> torch.Tensor:
    r"""The actor-critic loss of a batch, a scalar tensor:

    .. math:: L(\theta, w) = -\frac1B \sum_j \hat A_j \log\pi_\theta(a_j \mid x_j)
              + c\, \frac1B \sum_j \bigl(G_j - V_w(x_j)\bigr)^2
              - \beta\, \frac1B \sum_j H\bigl(\pi_\theta(\cdot \mid x_j)\bigr),
              \qquad \hat A_j = G_j - V_w(x_j)

    The SCOOL deck's :math:`\mathcal L_{AC}(\theta) = -(Q - V)\log\pi^\theta` for the actor,
    plus the critic's squared error. The advantage multiplies :math:`\nabla\log\pi` as a
    **number**: it is detached, so that the actor's term sends no gradient into the critic
    (otherwise the critic would learn to make :math:`V` large where :math:`\log\pi` is
    large, not to predict returns). ``target`` :math:`G_j` (an n-step or :math:`\lambda`
    return) is a constant. The entropy bonus is **subtracted** from the loss (the objective
    adds :math:`+\beta H`: more entropy, more exploration). Shapes: ``log_prob``, ``value``,
    ``target``, ``entropy`` (B,) -> scalar.
    """
    if log_prob.shape != value.shape:
        raise ValueError(f"log_prob {tuple(log_prob.shape)} and value {tuple(value.shape)} "
                         "must have the same shape (B,)")
    target = _t(target, value).detach()
    if target.shape != value.shape:
        raise ValueError(f"target {tuple(target.shape)} must have the shape of value "
                         f"{tuple(value.shape)}")
    advantage = (target - value).detach()          # a number for the actor, no graph
    loss = -(advantage * log_prob).mean() + value_coef * (target - value).pow(2).mean()
    if entropy is not None and beta:
        loss = loss - beta * entropy.mean()
    return loss


def ppo_clip_loss(log_prob: torch.Tensor, old_log_prob, advantage, *,
                  clip: float = 0.2) -> torch.Tensor:
    r"""PPO's clipped surrogate, as a loss to minimise (Schulman et al., 2017, eq. 7):

    .. math:: L(\theta) = -\frac1B \sum_j \min\bigl(\rho_j \hat A_j,\
              \mathrm{clip}(\rho_j, 1 - \epsilon, 1 + \epsilon)\, \hat A_j\bigr),
              \qquad \rho_j = \frac{\pi_\theta(a_j \mid x_j)}{\pi_{\theta_\text{old}}(a_j
              \mid x_j)} = e^{\log\pi_\theta - \log\pi_{\theta_\text{old}}}

    The Aguzzi deck's "surrogate objective function to avoid too large policy updates": once
    the ratio has moved by more than :math:`\epsilon` in the direction the advantage favours
    (:math:`\rho > 1 + \epsilon` with :math:`\hat A > 0`, :math:`\rho < 1 - \epsilon` with
    :math:`\hat A < 0`), the term is constant and its gradient is zero; in the other
    direction it is not clipped (the min keeps the pessimistic value). Properties: at
    :math:`\rho = 1` its value and gradient are those of the policy-gradient loss
    :math:`-\hat A\,\rho` (whose gradient is :math:`-\hat A \nabla\log\pi`); the clipped
    objective is never above the unclipped one, so this loss is never below
    :math:`-\frac1B\sum_j \rho_j \hat A_j`. ``old_log_prob`` and ``advantage`` are constants
    (detached). Shapes: (B,) each -> scalar.
    """
    clip = _checks.check_unit(clip, "clip")
    old = _t(old_log_prob, log_prob).detach()
    adv = _t(advantage, log_prob).detach()
    if old.shape != log_prob.shape or adv.shape != log_prob.shape:
        raise ValueError(f"log_prob {tuple(log_prob.shape)}, old_log_prob {tuple(old.shape)} "
                         f"and advantage {tuple(adv.shape)} must have the same shape (B,)")
    ratio = torch.exp(log_prob - old)
    unclipped = ratio * adv
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv
    return -torch.min(unclipped, clipped).mean()


def sac_targets(reward, next_q1, next_q2, next_log_prob, terminated, *, gamma: float,
                alpha: float) -> torch.Tensor:
    r"""SAC's soft Bellman targets (Haarnoja et al., 2018; clipped double Q of Fujimoto et
    al., 2018):

    .. math:: y = r + \gamma (1 - d)\Bigl(\min_{i=1,2} Q_{w_i^-}(x', a')
              - \beta \log \pi_\theta(a' \mid x')\Bigr), \qquad a' \sim \pi_\theta(\cdot
              \mid x')

    The minimum of the two target critics fights the overestimation that a max (or an
    actor climbing one critic) causes; :math:`-\beta\log\pi` (:math:`\beta` the temperature,
    the argument ``alpha``) is an entropy **bonus**
    (rare actions, large :math:`-\log\pi`, raise the target). A truncated step has
    ``terminated = 0`` and bootstraps. Shapes: all (B,) -> (B,); returned without graph.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    with torch.no_grad():
        q1 = _t(next_q1)
        r, q2, lp, d = (_t(x, q1) for x in (reward, next_q2, next_log_prob, terminated))
        return r + gamma * (1.0 - d) * (torch.min(q1, q2) - float(alpha) * lp)


# -------------------------------------------------------------------------------------------
# networks
# -------------------------------------------------------------------------------------------
def _categorical(logits: torch.Tensor, action: torch.Tensor):
    """log pi(a | x) (B,) and the entropy (B,) of softmax(logits) (B, A)."""
    logp_all = torch.log_softmax(logits, dim=-1)
    logp = logp_all.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
    entropy = -(logp_all.exp() * logp_all).sum(-1)
    return logp, entropy
