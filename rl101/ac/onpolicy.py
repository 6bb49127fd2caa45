r"""The batched on-policy learners: PPO (Schulman et al., 2017) and A2C (Mnih et al., 2016)
on N copies of the environment; part of :mod:`rl101.ac`.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks
from rl101._deep import (
    HISTORY_DTYPE,
    MLP,
    Trained,
    observation_encoder,
    sample_categorical,
    torch_generator,
    torch_threads,
    value_loss,
)
from rl101.ac.episodic import _check_env, _progress
from rl101.ac.losses import _categorical, gae, ppo_clip_loss


# -------------------------------------------------------------------------------------------
# A2C and PPO: N copies of the environment in lock-step, rollouts of T steps
# -------------------------------------------------------------------------------------------
class _Rollout(NamedTuple):
    obs: np.ndarray          # (T, N, obs_dim)
    action: np.ndarray       # (T, N)
    log_prob: np.ndarray     # (T, N)
    value: np.ndarray        # (T, N)
    reward: np.ndarray       # (T, N)
    next_value: np.ndarray   # (T, N), V of the observation each step returned
    terminated: np.ndarray   # (T, N)
    done: np.ndarray         # (T, N)


class _Envs:
    """N copies of one environment stepped in lock-step, reset by hand when an episode ends
    (so that the step's own final observation is kept for the bootstrap)."""

    def __init__(self, env, n, rng, encode):
        self.envs = [env] + [copy.deepcopy(env) for _ in range(n - 1)]
        self.encode = encode
        self.obs = np.stack([encode(e.reset(seed=int(s))[0])
                             for e, s in zip(self.envs, rng.integers(2**31, size=n), strict=True)])
        self.ret = np.zeros(n)
        self.len = np.zeros(n, dtype=np.int64)

    def step(self, actions, history, step):
        n = len(self.envs)
        out = dict(next_obs=np.empty_like(self.obs), reward=np.zeros(n), term=np.zeros(n),
                   done=np.zeros(n))
        new_obs = np.empty_like(self.obs)
        for i, (e, a) in enumerate(zip(self.envs, actions, strict=True)):
            o, r, term, trunc, _ = e.step(int(a))
            x = self.encode(o)
            out["next_obs"][i], out["reward"][i], out["term"][i] = x, r, term
            self.ret[i] += float(r)
            self.len[i] += 1
            if term or trunc:
                out["done"][i] = 1.0
                history.append((self.ret[i], self.len[i], bool(term), step))
                self.ret[i], self.len[i] = 0.0, 0
                x = self.encode(e.reset()[0])
            new_obs[i] = x
        self.obs = new_obs
        return out


def _on_policy(algo, env, *, n_steps, rng, n_envs, rollout, gamma, lam, lr, anneal_lr,
               n_epochs, batch_size, clip, anneal_clip, clip_value, value_coef, beta,
               max_grad_norm, normalize_advantage, orthogonal_init, hidden,
               bootstrap_truncation, threads, progress, callback, callback_every):
    who = algo
    rng = _checks.check_rng(rng, who)
    _check_env(env, who)
    n_steps = _checks.check_positive_int(n_steps, "n_steps", who)
    N = _checks.check_positive_int(n_envs, "n_envs", who)
    T = _checks.check_positive_int(rollout, "rollout", who)
    gamma = _checks.check_unit(gamma, "gamma", who)
    lam = _checks.check_unit(lam, "lam", who)
    _checks.check_positive(lr, "lr", who)
    n_epochs = _checks.check_positive_int(n_epochs, "n_epochs", who)
    _checks.check_positive_int(callback_every, "callback_every", who)
    B = T * N
    mb = B if batch_size is None else min(_checks.check_positive_int(batch_size, "batch_size",
                                                                     who), B)
    _checks.check_callable(callback, "callback", who)
    encode, obs_dim = observation_encoder(env.observation_space)
    n_actions = int(env.action_space.n)
    n_updates = max(1, n_steps // B)

    with torch_threads(threads):
        g = torch_generator(rng)
        actor = MLP(obs_dim, n_actions, hidden, orthogonal=orthogonal_init, out_gain=0.01,
                    generator=g)
        critic = MLP(obs_dim, 1, hidden, orthogonal=orthogonal_init, out_gain=1.0, generator=g)
        params = list(actor.parameters()) + list(critic.parameters())
        optimizer = torch.optim.Adam(params, lr=lr, eps=1e-5)
        envs = _Envs(env, N, rng, encode)
        history, losses, evaluations, clip_fracs = [], [], [], []
        start = time.perf_counter()
        step = 0

        def snapshot():
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start, "clip_fraction": clip_fracs}
            return Trained({"actor": actor, "critic": critic},
                           np.array(history, dtype=HISTORY_DTYPE), np.array(losses), encode,
                           info, kind="logits")

        next_check = callback_every
        for update in _progress(range(n_updates), progress, who):
            frac = 1.0 - update / n_updates          # 1 -> 1/n_updates: linear annealing
            for group in optimizer.param_groups:
                group["lr"] = lr * frac if anneal_lr else lr
            eps_clip = clip * frac if anneal_clip else clip

            # -- collect T steps from each of the N copies ------------------------------
            buf = {k: np.zeros((T, N)) for k in ("action", "log_prob", "value", "reward",
                                                 "terminated", "done")}
            obs_buf = np.zeros((T, N, obs_dim), dtype=np.float32)
            next_obs_buf = np.zeros((T, N, obs_dim), dtype=np.float32)
            for t in range(T):
                x = torch.from_numpy(envs.obs)
                with torch.no_grad():
                    logits = actor(x)
                    v = critic(x)[:, 0]
                a = sample_categorical(logits, rng)
                logp, _ = _categorical(logits, torch.from_numpy(a))
                obs_buf[t] = envs.obs
                step += N
                out = envs.step(a, history, step)
                buf["action"][t], buf["log_prob"][t], buf["value"][t] = a, logp.numpy(), v.numpy()
                buf["reward"][t], buf["done"][t] = out["reward"], out["done"]
                # the ablation "truncation = termination" drops the bootstrap at time limits
                buf["terminated"][t] = out["done"] if not bootstrap_truncation else out["term"]
                next_obs_buf[t] = out["next_obs"]
            with torch.no_grad():
                next_v = critic(torch.from_numpy(next_obs_buf.reshape(B, obs_dim)))[:, 0]
            next_v = next_v.numpy().reshape(T, N)
            adv = gae(buf["reward"], buf["value"], next_v, buf["terminated"], buf["done"],
                      gamma=gamma, lam=lam)
            ret = adv + buf["value"]                 # the lambda-returns: the critic's target

            # -- learn: n_epochs passes over the rollout in minibatches ----------------
            X = torch.from_numpy(obs_buf.reshape(B, obs_dim))
            A_ = torch.from_numpy(buf["action"].reshape(B)).long()
            OLD = torch.from_numpy(buf["log_prob"].reshape(B)).float()
            ADV = torch.from_numpy(adv.reshape(B)).float()
            RET = torch.from_numpy(ret.reshape(B)).float()
            V_OLD = torch.from_numpy(buf["value"].reshape(B)).float()
            for _ in range(n_epochs):
                perm = rng.permutation(B)
                for i in range(0, B, mb):
                    idx = torch.from_numpy(perm[i:i + mb])
                    logp, ent = _categorical(actor(X[idx]), A_[idx])
                    v = critic(X[idx])[:, 0]
                    adv_mb = ADV[idx]
                    if normalize_advantage and len(idx) > 1:
                        adv_mb = (adv_mb - adv_mb.mean()) / (adv_mb.std() + 1e-8)
                    if algo == "ppo":
                        pg = ppo_clip_loss(logp, OLD[idx], adv_mb, clip=eps_clip)
                        with torch.no_grad():
                            clip_fracs.append(float(((logp - OLD[idx]).exp() - 1).abs()
                                                    .gt(eps_clip).float().mean()))
                    else:
                        pg = -(adv_mb.detach() * logp).mean()
                    vl = value_loss(v, RET[idx], V_OLD[idx], clip=clip_value)
                    loss = pg + value_coef * vl - beta * ent.mean()
                    optimizer.zero_grad()
                    loss.backward()
                    if max_grad_norm is not None:
                        nn.utils.clip_grad_norm_(params, max_grad_norm)
                    optimizer.step()
                    losses.append(float(loss.detach()))
            if callback is not None and (step >= next_check or update == n_updates - 1):
                next_check += callback_every
                out = callback(step, snapshot())
                evaluations.append((step, out))
                if out is StopIteration:
                    break
        return snapshot()


def ppo(
    env: gym.Env,
    *,
    n_steps: int,
    rng: np.random.Generator,
    n_envs: int = 8,
    rollout: int = 32,
    gamma: float = 0.98,
    lam: float = 0.8,
    lr: float = 1e-3,
    anneal_lr: bool = True,
    n_epochs: int = 20,
    batch_size: int | None = 256,
    clip: float = 0.2,
    anneal_clip: bool = True,
    clip_value: float | None = None,
    value_coef: float = 0.5,
    beta: float = 0.0,
    max_grad_norm: float | None = 0.5,
    normalize_advantage: bool = True,
    orthogonal_init: bool = True,
    hidden: int = 64,
    bootstrap_truncation: bool = True,
    threads: int | None = 1,
    progress: bool = False,
    callback: Callable[[int, Trained], Any] | None = None,
    callback_every: int = 10_000,
) -> Trained:
    r"""Proximal policy optimisation with the clipped surrogate (Schulman et al., 2017).

    Repeat: run the current policy :math:`\pi_{\theta_\text{old}}` for ``rollout`` steps in
    each of ``n_envs`` copies of ``env``; compute the advantages :math:`\hat A_t` by
    :func:`gae` and the critic's targets :math:`\hat A_t + V(x_t)` (the
    :math:`\lambda`-returns); then ``n_epochs`` passes over the ``rollout * n_envs`` samples
    in shuffled minibatches, each one gradient step (Adam) on

    .. math:: L = L^\text{CLIP}(\theta) + c\, L^V(w) - \beta\, H(\pi_\theta)

    (:func:`ppo_clip_loss`, :func:`value_loss`). Several epochs reuse the data, which a plain
    policy gradient cannot (its gradient is valid only at :math:`\theta_\text{old}`); the
    clip keeps :math:`\pi_\theta` near :math:`\pi_{\theta_\text{old}}` -- "avoid too large
    policy updates" (the Aguzzi deck). PPO is on-policy (the RL 101 deck's review question
    10): each rollout is used for one round of updates, then thrown away.

    The defaults are RL Baselines3 Zoo's tuned PPO for CartPole-v1 (8 environments, 32
    steps each, minibatches of 256, 20 epochs, :math:`\gamma = 0.98`, :math:`\lambda = 0.8`,
    learning rate :math:`10^{-3}` and clip 0.2 both annealed linearly to 0, no entropy
    bonus) with Stable-Baselines3's implementation details: separate 64 x 64 ``tanh``
    networks, orthogonal initialisation, advantages normalised per minibatch, gradient norm
    clipped at 0.5, no value clipping, Adam's :math:`\epsilon = 10^{-5}`. Each detail is a
    keyword, for the chapter's ablation; ``bootstrap_truncation=False`` treats CartPole's
    time limit as a termination (the classic bug).

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions; Box or Discrete observations. The other ``n_envs - 1`` copies are
        ``copy.deepcopy(env)``; each is reset with a seed from ``rng``.
    n_steps : int
        Environment steps in total (over all copies), rounded down to whole rollouts.
    rng : numpy.random.Generator
        The only source of randomness.
    n_envs, rollout : int
        Copies of the environment and steps per copy per rollout.
    gamma, lam : float
        Discount and GAE's :math:`\lambda`.
    lr, anneal_lr : float, bool
        Adam's learning rate, annealed linearly to 0 over the run when ``anneal_lr``.
    n_epochs, batch_size : int
        Passes over each rollout and minibatch size (None: the whole rollout).
    clip, anneal_clip : float, bool
        The clip range :math:`\epsilon` of the ratio, annealed like the learning rate.
    clip_value : float, optional
        Clip the value's change to :math:`\pm` this (None: no value clipping).
    value_coef, beta : float
        Weights of the value loss and of the entropy bonus.
    max_grad_norm : float, optional
        Clip the global gradient norm (None: no clipping).
    normalize_advantage, orthogonal_init : bool
        The implementation details of the ablation.
    hidden : int
        Width of the two hidden layers of each network.
    bootstrap_truncation : bool
        Bootstrap from :math:`V` at a truncation (correct); False treats it as terminal.
    threads, progress, callback, callback_every
        As :func:`rl101.dqn.dqn` (the callback is called after the first rollout past each
        multiple of ``callback_every`` steps, and after the last).

    Returns
    -------
    Trained
        ``info["clip_fraction"]``: per minibatch, the share of ratios outside
        :math:`1 \pm \epsilon`.

    References
    ----------
    Schulman et al. (2017), Algorithm 1; Schulman et al. (2016) (GAE); Huang et al. (2022)
    (the implementation details); Raffin et al. (2021) (SB3, the RL Zoo).
    """
    return _on_policy("ppo", env, n_steps=n_steps, rng=rng, n_envs=n_envs, rollout=rollout,
                      gamma=gamma, lam=lam, lr=lr, anneal_lr=anneal_lr, n_epochs=n_epochs,
                      batch_size=batch_size, clip=_checks.check_unit(clip, "clip"),
                      anneal_clip=anneal_clip, clip_value=clip_value, value_coef=value_coef,
                      beta=beta, max_grad_norm=max_grad_norm,
                      normalize_advantage=normalize_advantage, orthogonal_init=orthogonal_init,
                      hidden=hidden, bootstrap_truncation=bootstrap_truncation, threads=threads,
                      progress=progress, callback=callback, callback_every=callback_every)


def a2c(env: gym.Env, *, n_steps: int, rng: np.random.Generator, n_envs: int = 8,
        rollout: int = 5, gamma: float = 0.99, lam: float = 1.0, lr: float = 7e-4,
        value_coef: float = 0.5, beta: float = 0.0, max_grad_norm: float | None = 0.5,
        normalize_advantage: bool = False, hidden: int = 64, threads: int | None = 1,
        progress: bool = False, callback: Callable[[int, Trained], Any] | None = None,
        callback_every: int = 10_000) -> Trained:
    r"""Advantage actor-critic, the synchronous A3C (Mnih et al., 2016; "A3C" in the RL 101
    deck: "Advantage: A = R - V(s)").

    ``n_envs`` copies step in lock-step for ``rollout`` steps; the advantages are the
    ``rollout``-step returns minus :math:`V` (:func:`gae` with :math:`\lambda = 1` over the
    short rollout, bootstrapped at its end) and **one** gradient step on
    :func:`actor_critic_loss`-style :math:`-\hat A\log\pi + c(G - V)^2 - \beta H` per rollout
    (no ratio, no clip: the data are used once). Defaults: Stable-Baselines3's A2C (5 steps,
    :math:`\gamma = 0.99`, learning rate :math:`7 \times 10^{-4}`, gradient norm 0.5), but
    with Adam instead of RMSprop. Returns :class:`Trained`.
    """
    return _on_policy("a2c", env, n_steps=n_steps, rng=rng, n_envs=n_envs, rollout=rollout,
                      gamma=gamma, lam=lam, lr=lr, anneal_lr=False, n_epochs=1,
                      batch_size=None, clip=0.0, anneal_clip=False, clip_value=None,
                      value_coef=value_coef, beta=beta, max_grad_norm=max_grad_norm,
                      normalize_advantage=normalize_advantage, orthogonal_init=True,
                      hidden=hidden, bootstrap_truncation=True, threads=threads,
                      progress=progress, callback=callback, callback_every=callback_every)
