r"""Deep Q-networks (DQN), Double DQN and prioritized replay, in PyTorch on the CPU.

Q-learning with a neural network in place of the table (the SCOOL deck: "trendy people call that
deep RL though there is only shallow networks most of the times"). The pieces, each a small
unit that the tests and the exercises check on its own:

* :class:`QNetwork` -- an MLP :math:`x \mapsto (Q(x, a; \theta))_a`, two hidden layers;
* :class:`ReplayBuffer` -- a FIFO memory of transitions, sampled uniformly (Lin, 1992);
  :class:`PrioritizedReplayBuffer` -- sampled in proportion to :math:`|\delta|^\alpha`, with
  importance weights (Schaul et al., 2016);
* :func:`dqn_targets` / :func:`double_dqn_targets` -- the regression targets (pure);
* :func:`dqn_loss` -- the loss of one minibatch, target under ``no_grad``;
* :func:`hard_update` / :func:`polyak_update` -- the target network :math:`\theta^-`;
* :func:`dqn` -- one readable training loop (Mnih et al., 2015, Algorithm 1) returning
  :class:`Trained` (the deep learners' one result type, :class:`rl101._deep.Trained`, of
  kind ``"q"``);
* :class:`OneHot` -- a wrapper that turns a ``Discrete`` observation into a one-hot vector,
  so that the same :func:`dqn` runs on FrozenLake and the book's gridworlds;
* :func:`maximization_bias` -- Sutton & Barto's example 6.7 (tabular Q-learning against
  Double Q-learning), the motivation of Double DQN.

Conventions (the design notes' deep-RL rules): CPU, small networks, one torch thread while
training (:func:`torch_threads` restores the previous setting); every random number comes
from ``rng`` -- networks are built from a ``torch.Generator`` seeded with
``rng.integers(2**63)``, minibatches, exploration and the first ``env.reset`` seed are drawn
from ``rng`` (no ``torch.manual_seed``, no ``random``); Gymnasium's ``terminated`` stops the
bootstrap, ``truncated`` does not.

References: Mnih et al. (2013, 2015); van Hasselt (2010); van Hasselt, Guez & Silver (2016);
Schaul, Quan, Antonoglou & Silver (2016); Hessel et al. (2018); Lin (1992); Sutton & Barto
(2018), sections 6.7 (maximization bias, Double Q-learning), 9-11 (function approximation);
CleanRL's ``dqn.py`` (Huang et al., 2022) for the shape of the loop; the SCOOL, RL 101 and
Aguzzi decks (neural Q-learning, Algorithm 1, replay buffer, target network, extensions).
"""

from __future__ import annotations

import copy
import numbers
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks

# the shared layer of the deep learners (moved from this module; re-exported here, where the
# notebooks, pages and tests import them)
from rl101._deep import (  # noqa: F401
    HISTORY_DTYPE,
    Batch,
    OneHot,
    QNetwork,
    ReplayBuffer,
    Trained,
    check_env,
    check_non_negative_int,
    evaluate,
    hard_update,
    observation_encoder,
    polyak_update,
    q_values,
    torch_generator,
    torch_threads,
)
from rl101._deep import adam as _adam
from rl101.schedules import LinearDecay, Schedule, as_schedule

__all__ = [
    "HISTORY_DTYPE",
    "Batch",
    "OneHot",
    "PrioritizedReplayBuffer",
    "QNetwork",
    "ReplayBuffer",
    "Trained",
    "double_dqn_targets",
    "dqn",
    "dqn_loss",
    "dqn_targets",
    "evaluate",
    "hard_update",
    "maximization_bias",
    "observation_encoder",
    "polyak_update",
    "q_values",
    "regression_loss",
    "torch_generator",
    "torch_threads",
]


class PrioritizedReplayBuffer(ReplayBuffer):
    r"""Proportional prioritized replay (Schaul et al., 2016).

    Transition :math:`i` is sampled with probability

    .. math:: P(i) = \frac{p_i^\omega}{\sum_k p_k^\omega}, \qquad p_i = |\delta_i| + \varepsilon

    (:math:`\omega` is the argument ``alpha``, Schaul et al.'s :math:`\alpha`) where
    :math:`\delta_i` is its latest TD error (new transitions get the largest priority
    seen so far, so that each is replayed at least once soon). Sampling in proportion to the
    error biases the expected gradient; the importance weights

    .. math:: w_i = \frac{(N\, P(i))^{-\beta}}{\max_j (N\, P(j))^{-\beta}}

    correct it fully when :math:`\beta = 1` (``beta`` is annealed from about 0.4 to 1). The
    paper uses a sum tree (:math:`O(\log N)` per draw); this reference recomputes the
    cumulative sum per minibatch, :math:`O(N)`, which is plenty for the small memories of the
    course. Prioritization makes **learning** faster by replaying the surprising transitions;
    it does not explore (the behaviour policy, not the memory, decides which states are
    visited).
    """

    def __init__(self, capacity: int, obs_dim: int, *, alpha: float = 0.6,
                 eps: float = 1e-6) -> None:
        super().__init__(capacity, obs_dim)
        self.alpha = float(alpha)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1]; got {alpha}")
        self.eps = float(eps)
        self.priority = np.zeros(self.capacity, dtype=np.float64)
        self.max_priority = 1.0

    def add(self, obs, action: int, reward: float, next_obs, terminated: bool) -> int:
        i = super().add(obs, action, reward, next_obs, terminated)
        self.priority[i] = self.max_priority
        return i

    def probabilities(self) -> np.ndarray:
        """:math:`P(i)` over the filled slots, shape (size,)."""
        p = self.priority[: self.size] ** self.alpha
        return p / p.sum()

    def sample(self, batch_size: int, rng: np.random.Generator, *, beta: float = 0.4) -> Batch:
        """``batch_size`` slots drawn with probability :math:`P(i)`, with their importance
        weights :math:`w_i` (normalised by the largest weight of the memory)."""
        n = self._check_sample(batch_size, rng)
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must lie in [0, 1]; got {beta}")
        P = self.probabilities()
        cdf = np.cumsum(P)
        idx = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"),
                         self.size - 1)
        w = (self.size * P[idx]) ** (-beta)
        w_max = (self.size * P.min()) ** (-beta)
        return self._batch(idx.astype(np.int64), w / w_max)

    def update_priorities(self, index, td_error) -> None:
        r"""Set :math:`p_i = |\delta_i| + \varepsilon` for the slots ``index`` (B,)."""
        p = np.abs(np.asarray(td_error, dtype=np.float64)) + self.eps
        self.priority[np.asarray(index, dtype=np.int64)] = p
        self.max_priority = max(self.max_priority, float(p.max()))


# -------------------------------------------------------------------------------------------
# targets, loss, target network (pure)
# -------------------------------------------------------------------------------------------
def dqn_targets(reward: torch.Tensor, next_q_target: torch.Tensor, terminated: torch.Tensor,
                gamma: float) -> torch.Tensor:
    r"""The DQN regression targets (Mnih et al., 2015, Algorithm 1):

    .. math:: y_j = \begin{cases} r_j & \text{if the episode terminates at } j+1 \\
              r_j + \gamma \max_{a'} \hat Q(x_{j+1}, a'; \theta^-) & \text{otherwise}
              \end{cases}

    written :math:`y = r + \gamma (1 - d) \max_{a'} \hat Q(x', a'; \theta^-)` with
    :math:`d` = ``terminated``. A *truncated* step (time limit) has ``terminated = 0`` and
    bootstraps. Shapes: ``reward`` (B,), ``next_q_target`` (B, A), ``terminated`` (B,)
    (bool or 0/1) -> (B,).
    """
    gamma = _checks.check_unit(gamma, "gamma")
    reward, next_q_target, done = _as_tensors(reward, next_q_target, terminated)
    return reward + gamma * (1.0 - done) * next_q_target.max(dim=-1).values


def double_dqn_targets(reward: torch.Tensor, next_q_online: torch.Tensor,
                       next_q_target: torch.Tensor, terminated: torch.Tensor,
                       gamma: float) -> torch.Tensor:
    r"""The Double DQN targets (van Hasselt, Guez & Silver, 2016): the online network
    **selects** the next action, the target network **evaluates** it,

    .. math:: y = r + \gamma (1 - d)\, \hat Q\bigl(x', \arg\max_{a'} Q(x', a'; \theta);
              \theta^-\bigr).

    Equal to :func:`dqn_targets` when the two networks agree. Shapes: ``reward`` (B,),
    ``next_q_online`` and ``next_q_target`` (B, A), ``terminated`` (B,) -> (B,).
    """
    gamma = _checks.check_unit(gamma, "gamma")
    reward, q_on, q_tg, done = _as_tensors(reward, next_q_online, next_q_target, terminated)
    if q_on.shape != q_tg.shape:
        raise ValueError(f"next_q_online {tuple(q_on.shape)} and next_q_target "
                         f"{tuple(q_tg.shape)} must have the same shape (B, A)")
    best = q_on.argmax(dim=-1, keepdim=True)
    return reward + gamma * (1.0 - done) * q_tg.gather(-1, best).squeeze(-1)


def _as_tensors(*xs) -> list[torch.Tensor]:
    dtype = next((x.dtype for x in xs if isinstance(x, torch.Tensor) and x.is_floating_point()),
                 torch.float32)
    out = [torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x).to(dtype)
           for x in xs]
    B = out[0].shape[0] if out[0].ndim else None
    for x in out:
        if x.ndim == 0 or x.shape[0] != B:
            raise ValueError(f"the batch dimensions differ: {[tuple(t.shape) for t in out]}")
    return out


def _batch_tensors(batch, dtype) -> tuple[torch.Tensor, ...]:
    """(obs, action, reward, next_obs, terminated) as tensors; batch is a Batch, a dict or a
    tuple in that order."""
    if isinstance(batch, dict):
        fields = [batch[k] for k in ("obs", "action", "reward", "next_obs", "terminated")]
    else:
        fields = list(batch)[:5]
    obs, action, reward, next_obs, done = (
        torch.as_tensor(np.asarray(f) if not isinstance(f, torch.Tensor) else f) for f in fields)
    return (obs.to(dtype), action.long(), reward.to(dtype), next_obs.to(dtype), done.to(dtype))


def q_and_targets(q_net: nn.Module, target_net: nn.Module, batch, gamma: float, *,
                  double: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The predictions :math:`Q(x_j, a_j; \theta)` (B,), with their graph, and the targets
    :math:`y_j` (B,), computed under ``torch.no_grad`` (a constant of the loss)."""
    dtype = next(q_net.parameters()).dtype
    obs, action, reward, next_obs, done = _batch_tensors(batch, dtype)
    # Q(x_j, a_j; theta): the value of the action actually taken, gathered from the A outputs
    q_taken = q_net(obs).gather(1, action.view(-1, 1)).squeeze(1)
    with torch.no_grad():  # the target is a number to regress on, not something to move
        next_target = target_net(next_obs)
        if double:
            y = double_dqn_targets(reward, q_net(next_obs), next_target, done, gamma)
        else:
            y = dqn_targets(reward, next_target, done, gamma)
    return q_taken, y


_LOSSES = ("huber", "mse")


def dqn_loss(q_net: nn.Module, target_net: nn.Module, batch, gamma: float, *,
             double: bool = False, loss: str = "huber", weight=None,
             return_td_errors: bool = False) -> torch.Tensor | tuple[torch.Tensor, np.ndarray]:
    r"""The loss of one minibatch, a scalar tensor whose gradient reaches ``q_net`` only.

    .. math:: L(\theta) = \frac{1}{B} \sum_j w_j\, \ell\bigl(y_j - Q(x_j, a_j; \theta)\bigr)

    with :math:`y_j` from :func:`dqn_targets` (or :func:`double_dqn_targets` when
    ``double``) computed under ``no_grad``; :math:`\ell(u) = u^2` (``loss="mse"``, the
    decks' :math:`(y_j - Q(\phi_j, a_j; \theta))^2`) or the Huber loss
    :math:`\ell(u) = u^2/2` for :math:`|u| \le 1`, :math:`|u| - 1/2` beyond (``"huber"``,
    Mnih et al.'s error clipping, PyTorch's ``smooth_l1_loss``). ``weight`` (B,) are
    importance weights (default 1). ``batch`` holds ``obs`` (B, obs_dim), ``action`` (B,),
    ``reward`` (B,), ``next_obs`` (B, obs_dim), ``terminated`` (B,): a :class:`Batch`, a
    dict, or a tuple in that order.

    With ``return_td_errors=True`` it returns ``(loss, delta)``, where ``delta`` (B,) float64
    numpy is :math:`y_j - Q(x_j, a_j; \theta)` without graph (prioritized replay's new
    priorities): :func:`dqn` calls this function once per gradient step.
    """
    loss = _checks.check_kind(loss, _LOSSES, "loss")
    q_taken, y = q_and_targets(q_net, target_net, batch, gamma, double=double)
    value = regression_loss(q_taken, y, loss=loss, weight=weight)
    if return_td_errors:
        return value, (y - q_taken).detach().double().numpy()
    return value


def regression_loss(q_taken: torch.Tensor, y: torch.Tensor, *, loss: str = "huber",
                    weight=None) -> torch.Tensor:
    r"""The second half of :func:`dqn_loss`, given the predictions and the targets:
    :math:`\frac{1}{B} \sum_j w_j\, \ell(y_j - Q_j)`, ``q_taken`` and ``y`` (B,) -> scalar.
    :func:`dqn` calls it with prioritized replay's importance weights ``weight`` (B,)."""
    loss = _checks.check_kind(loss, _LOSSES, "loss")
    per_sample = (y - q_taken).pow(2) if loss == "mse" else \
        torch.nn.functional.smooth_l1_loss(q_taken, y, reduction="none")
    if weight is not None:
        per_sample = per_sample * torch.as_tensor(np.asarray(weight), dtype=per_sample.dtype)
    return per_sample.mean()


# -------------------------------------------------------------------------------------------
# the learner
# -------------------------------------------------------------------------------------------
def dqn(
    env: gym.Env,
    *,
    n_steps: int,
    rng: np.random.Generator,
    double: bool = True,
    gamma: float = 0.99,
    hidden: int | tuple[int, int] = 256,
    lr: float | Schedule = 2.3e-3,
    batch_size: int = 128,
    buffer_size: int = 100_000,
    learning_starts: int = 1000,
    train_freq: int = 256,
    gradient_steps: int = 64,
    target_update: int = 10,
    tau: float = 1.0,
    epsilon: float | Schedule | None = None,
    exploration_fraction: float = 0.16,
    final_epsilon: float = 0.04,
    loss: str = "huber",
    max_grad_norm: float | None = 10.0,
    prioritized: bool = False,
    priority_alpha: float = 0.6,
    priority_beta: float | Schedule = 0.4,
    threads: int | None = 1,
    progress: bool = False,
    callback: Callable[[int, Trained], Any] | None = None,
    callback_every: int = 1000,
    final_lr: float | None = 0.0,
    keep_best: bool = False,
    replay: bool = True,
    target_network: bool = True,
    q_network: Callable[..., nn.Module] | None = None,
) -> Trained:
    r"""Deep Q-learning with experience replay and a target network (Mnih et al., 2015).

    Algorithm 1 of the paper (the RL 101 deck), with the terminal case:

    * initialise the replay memory :math:`\mathcal{D}`, the Q-network :math:`\theta` and the
      target network :math:`\theta^- = \theta`;
    * every step: with probability :math:`\epsilon` a random action, otherwise
      :math:`\arg\max_a Q(x_t, a; \theta)`; execute it, observe :math:`r_t, x_{t+1}`; store
      :math:`(x_t, a_t, r_t, x_{t+1}, \text{terminated})` in :math:`\mathcal{D}`;
    * every ``train_freq`` steps, ``gradient_steps`` times: sample a minibatch, set
      :math:`y_j = r_j` if :math:`x_{j+1}` is terminal, else
      :math:`r_j + \gamma \max_{a'} \hat Q(x_{j+1}, a'; \theta^-)`, and take a gradient step
      on :math:`(y_j - Q(x_j, a_j; \theta))^2` (Huber by default) with Adam;
    * every ``target_update`` steps, :math:`\theta^- \leftarrow \xi \theta + (1 - \xi)
      \theta^-` with :math:`\xi` = ``tau`` (``tau = 1``: the hard copy "every C steps reset
      :math:`\hat Q = Q`").

    The defaults are RL Baselines3 Zoo's tuned DQN settings for CartPole-v1 (with which
    Stable-Baselines3's DQN solves it in 50,000 steps): 256 x 256 units, Adam at
    :math:`2.3 \times 10^{-3}`, 128 gradient steps every 256 environment steps,
    :math:`\theta^- \leftarrow \theta` every 10 steps, :math:`\epsilon` from 1 to 0.04 over
    the first 16 % of the run; with three changes so that the **final** network holds its
    policy, not only some network along the way (issue 18; ``python -m rl101.bench.dqn``
    measures them on 10 seeds): Double DQN targets (``double=True``; van Hasselt et al.,
    2016), a learning rate that decays linearly to 0 over the run (``final_lr=0``, the zoo's
    ``lin_`` schedules), and minibatches of 128 with 64 gradient steps per training phase
    instead of 64 and 128 (the same number of sampled transitions, half as many and less
    noisy steps). ``double=False, final_lr=None, batch_size=64, gradient_steps=128`` is the
    zoo's recipe as it is (:data:`rl101.bench.dqn.ZOO_RL101`).

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions; a ``Box`` observation space, or a ``Discrete`` one (then observations
        are one-hot encoded, as :class:`OneHot` does). Episodes end when ``terminated``
        (no bootstrap) or ``truncated`` (a time limit: stored with ``terminated = False``,
        the target bootstraps).
    n_steps : int
        Number of environment steps.
    rng : numpy.random.Generator
        The only source of randomness (network initialisation through a ``torch.Generator``
        seeded from it, exploration, minibatches, the first ``env.reset`` seed).
    double : bool
        Double DQN targets (:func:`double_dqn_targets`); default True (before issue 18:
        False).
    gamma : float
        Discount factor in [0, 1].
    hidden : int or (int, int)
        Widths of the two hidden layers.
    lr : float or Schedule
        Adam's learning rate: a number, or a schedule of the environment step (read at each
        gradient step).
    final_lr : float, optional
        With a number ``lr`` (not read with a schedule): decay the learning rate linearly
        from ``lr`` to ``final_lr`` (>= 0) over the ``n_steps`` steps (SB3's and the zoo's
        ``lin_`` schedules). Default 0 (the decay to zero); None: a constant ``lr``.
    batch_size : int
        Minibatch size :math:`B` (default 128; the zoo's: 64).
    buffer_size : int
        Replay capacity :math:`N` (FIFO).
    learning_starts : int
        Environment steps of experience collected before the first gradient step.
    train_freq, gradient_steps : int
        ``gradient_steps`` gradient steps every ``train_freq`` environment steps (default 64
        every 256; CleanRL: 1 every 10; the zoo: 128 every 256).
    target_update : int
        The target network is updated every ``target_update`` environment steps (the decks'
        C).
    tau : float
        1 for a hard copy; below 1, a Polyak average (:func:`polyak_update`).
    epsilon : float or Schedule, optional
        Exploration rate as a number or a schedule of the step; default: a linear decay
        from 1 to ``final_epsilon`` over ``exploration_fraction * n_steps`` steps.
    exploration_fraction, final_epsilon : float
        The default schedule's parameters.
    loss : {"huber", "mse"}
        The regression loss (:func:`dqn_loss`).
    max_grad_norm : float, optional
        Clip the gradient's norm (None: no clipping).
    prioritized : bool
        Prioritized replay (:class:`PrioritizedReplayBuffer`) with ``priority_alpha`` and
        importance-weight exponent ``priority_beta`` (a number, or a schedule of the step,
        annealed toward 1 in the paper).
    threads : int, optional
        ``torch.set_num_threads`` while training (restored afterwards; None: unchanged).
    progress : bool
        A tqdm progress bar over steps.
    callback : callable, optional
        ``callback(step, trained)`` every ``callback_every`` steps (and after the last one)
        with the current :class:`Trained`; what it returns is recorded in
        ``info["evaluations"]``; returning ``StopIteration`` (the class) stops training.
    keep_best : bool
        Evaluation-based checkpoint keeping, an explicit option (default False: the result is
        the **final** network). With True, ``callback`` must return a number (a score, e.g.
        the mean greedy return); a copy of the online network is kept at every evaluation
        that beats the best so far (the first one among ties), and the returned ``q_net`` is
        that copy. ``info["kept"]`` says which network came back (``"final"`` or
        ``"best"``), ``info["best"]`` gives ``(step, score)`` of the kept one, and
        ``info["final_q_net"]`` is the final online network.
    replay : bool
        The replay memory (default True). False switches it off: the memory holds only the
        last ``batch_size`` transitions (``buffer_size`` is not read), so each minibatch is
        drawn from consecutive, correlated experience, with the same number and size of
        gradient steps (the ablation of Mnih et al., 2015, Extended Data Table 3;
        :mod:`rl101.bench.dqn_ablation`). Not with ``prioritized``.
    target_network : bool
        The target network :math:`\theta^-` (default True). False switches it off: the
        targets are computed by the online network itself, under ``no_grad``
        (``target_update`` and ``tau`` are not read; ``target_net`` is ``q_net``).
    q_network : callable, optional
        Builds the online network, ``q_network(obs_dim, n_actions, hidden,
        generator=torch_generator)`` -> ``nn.Module`` mapping (..., obs_dim) to
        (..., n_actions) (e.g. a dueling network); default :class:`QNetwork`.

    Returns
    -------
    Trained
        The deep learners' one result type (:class:`rl101._deep.Trained`) of kind ``"q"``:
        ``q_net`` and ``target_net`` (the online and target networks; with ``keep_best``,
        ``q_net`` is the kept copy), ``history`` (:data:`HISTORY_DTYPE`, one row per
        finished episode), ``losses`` (n_updates,), ``encode`` (obs -> float32 vector),
        ``info`` (``steps``, ``updates``, ``seconds``, ``evaluations`` as (step, value)
        pairs, ``kept``; ``best`` and ``final_q_net`` with ``keep_best``); ``act(obs)``,
        ``q(obs)`` and ``greedy_table(n_states)``.

    Raises
    ------
    TypeError
        ``env`` not a gymnasium.Env, non-discrete actions, ``rng`` not a Generator, a count
        that is not an integer, a callback or ``q_network`` that is not callable, a switch
        (``replay``, ``target_network``) that is not a bool.
    ValueError
        Hyper-parameters out of range.

    References
    ----------
    Mnih et al. (2015), Algorithm 1 and Methods; van Hasselt et al. (2016); Schaul et al.
    (2016); Raffin et al. (2021), Stable-Baselines3 and the RL Zoo; Huang et al. (2022),
    CleanRL.
    """
    # -- checks ------------------------------------------------------------------------------
    rng = _checks.check_rng(rng, "dqn")
    check_env(env, "dqn", discrete=True)
    n_steps = _checks.check_positive_int(n_steps, "n_steps", "dqn")
    gamma = _checks.check_unit(gamma, "gamma", "dqn")
    for name, v in (("batch_size", batch_size), ("buffer_size", buffer_size),
                    ("train_freq", train_freq), ("gradient_steps", gradient_steps),
                    ("target_update", target_update), ("callback_every", callback_every)):
        _checks.check_positive_int(v, name, "dqn")
    check_non_negative_int(learning_starts, "learning_starts", "dqn")
    tau = _checks.check_unit(tau, "tau", "dqn")
    if isinstance(lr, Schedule):     # a schedule is used as it is (final_lr is not read)
        lr_s = as_schedule(lr, name="lr", low=0.0, high=float("inf"), low_open=True)
    else:
        _checks.check_positive(lr, "lr", "dqn")
        if final_lr is None:
            lr_s = as_schedule(float(lr), name="lr", low=0.0, high=float("inf"), low_open=True)
        else:
            if not _checks._is_real(final_lr):
                raise TypeError(f"dqn: final_lr must be a number >= 0 or None; got "
                                f"{final_lr!r}")
            if not 0.0 <= float(final_lr):
                raise ValueError(f"dqn: final_lr must be a number >= 0; got {final_lr!r}")
            if final_lr > lr:
                raise ValueError(f"dqn: final_lr ({final_lr}) must not exceed lr ({lr})")
            lr_s = LinearDecay(float(lr), float(final_lr),
                               n_steps / (float(lr) - float(final_lr)), per="step") \
                if final_lr < lr else as_schedule(float(lr), name="lr", low=0.0,
                                                  high=float("inf"), low_open=True)
    loss = _checks.check_kind(loss, _LOSSES, "loss", "dqn")
    if epsilon is None:
        final = _checks.check_unit(final_epsilon, "final_epsilon", "dqn")
        fraction = _checks.check_unit(exploration_fraction, "exploration_fraction", "dqn")
        # from 1 down to final_epsilon over fraction * n_steps steps (at least one step);
        # final_epsilon = 1 is a constant 1 (a decay of zero length)
        epsilon = 1.0 if final == 1.0 else LinearDecay(
            1.0, final, max(1.0, fraction * n_steps) / (1.0 - final), per="step")
    eps_s = as_schedule(epsilon, name="epsilon", low=0.0, high=1.0)
    beta_s = as_schedule(priority_beta, name="priority_beta", low=0.0, high=1.0)
    _checks.check_callable(callback, "callback", "dqn")
    if keep_best and callback is None:
        raise ValueError("dqn: keep_best=True needs a callback that returns a score")
    for name, v in (("replay", replay), ("target_network", target_network)):
        if not isinstance(v, (bool, np.bool_)):
            raise TypeError(f"dqn: {name} must be True or False; got {v!r}")
    if prioritized and not replay:
        raise ValueError("dqn: prioritized replay needs the replay memory (replay=True)")
    _checks.check_callable(q_network, "q_network", "dqn")
    n_actions = int(env.action_space.n)
    encode, obs_dim = observation_encoder(env.observation_space)

    with torch_threads(threads):
        # -- the networks: theta, and theta^- = theta (a copy) -------------------------------
        q_net = (QNetwork if q_network is None else q_network)(
            obs_dim, n_actions, hidden, generator=torch_generator(rng))
        if target_network:
            target_net = copy.deepcopy(q_net)
            for p in target_net.parameters():
                p.requires_grad_(False)
        else:   # no target network: the online network computes its own targets (no_grad)
            target_net = q_net
        optimizer = _adam(q_net.parameters(), lr_s(0))
        # no replay: a memory of the last batch_size transitions, which is the minibatch
        capacity = buffer_size if replay else batch_size
        memory = (PrioritizedReplayBuffer(capacity, obs_dim, alpha=priority_alpha)
                  if prioritized else ReplayBuffer(capacity, obs_dim))

        history, losses, evaluations = [], [], []
        best: dict = {}       # keep_best: the best evaluated network so far
        start = time.perf_counter()

        def snapshot(step: int, final: bool = False) -> Trained:
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start, "kept": "final"}
            net = q_net
            if final and keep_best and best:
                net = best["net"]
                info.update(kept="best", best=(best["step"], best["score"]), final_q_net=q_net)
            return Trained({"q_net": net, "target_net": target_net},
                           np.array(history, dtype=HISTORY_DTYPE), np.array(losses), encode,
                           info, kind="q")

        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        x = encode(obs)
        ep_return, ep_length = 0.0, 0
        steps = range(n_steps)
        if progress:
            from tqdm.auto import tqdm
            steps = tqdm(steps, desc="dqn", unit="step", leave=False)
        step = 0
        for step in steps:
            # -- act: epsilon-greedy on Q(x, .; theta) ---------------------------------------
            if rng.random() < eps_s(step):
                action = int(rng.integers(n_actions))
            else:
                with torch.no_grad():
                    action = int(q_net(torch.from_numpy(x)).argmax())
            obs2, reward, terminated, truncated, _ = env.step(action)
            x2 = encode(obs2)
            # -- store: a truncated step is not terminal (the target will bootstrap) ---------
            memory.add(x, action, float(reward), x2, bool(terminated))
            ep_return += float(reward)
            ep_length += 1
            if terminated or truncated:
                history.append((ep_return, ep_length, bool(terminated), step + 1))
                obs, _ = env.reset()
                x = encode(obs)
                ep_return, ep_length = 0.0, 0
            else:
                x = x2

            # -- learn: gradient steps on minibatches from the memory ------------------------
            if step + 1 >= learning_starts and (step + 1) % train_freq == 0:
                for group in optimizer.param_groups:
                    group["lr"] = lr_s(step)
                for _ in range(gradient_steps):
                    if prioritized:
                        batch = memory.sample(batch_size, rng, beta=beta_s(step))
                    else:
                        batch = memory.sample(batch_size, rng)
                    # the tested loss (dqn_loss); its TD errors feed the priorities
                    value, delta = dqn_loss(q_net, target_net, batch, gamma, double=double,
                                            loss=loss,
                                            weight=batch.weight if prioritized else None,
                                            return_td_errors=True)
                    if prioritized:
                        memory.update_priorities(batch.index, delta)
                    optimizer.zero_grad()
                    value.backward()
                    if max_grad_norm is not None:
                        nn.utils.clip_grad_norm_(q_net.parameters(), max_grad_norm)
                    optimizer.step()
                    losses.append(value.item())

            # -- the target network: every C steps ------------------------------------------
            if target_network and (step + 1) % target_update == 0:
                if tau == 1.0:
                    hard_update(target_net, q_net)
                else:
                    polyak_update(target_net, q_net, tau)

            if callback is not None and ((step + 1) % callback_every == 0
                                         or step + 1 == n_steps):
                out = callback(step + 1, snapshot(step + 1))
                evaluations.append((step + 1, out))
                if out is StopIteration:
                    break
                if keep_best:
                    if isinstance(out, bool) or not isinstance(out, numbers.Real) \
                            or out != out:
                        raise TypeError(f"dqn: keep_best=True needs a callback that returns a "
                                        f"number (a score, not NaN); it returned {out!r}")
                    if not best or float(out) > best["score"]:
                        best.update(step=step + 1, score=float(out), net=copy.deepcopy(q_net))
        return snapshot(step + 1, final=True)


# -------------------------------------------------------------------------------------------
# maximization bias (Sutton & Barto, example 6.7)
# -------------------------------------------------------------------------------------------
def maximization_bias(*, n_runs: int, n_episodes: int, double: bool, rng: np.random.Generator,
                      n_b_actions: int = 10, alpha: float = 0.1, epsilon: float = 0.1,
                      mean: float = -0.1, std: float = 1.0) -> np.ndarray:
    r"""Sutton & Barto's example 6.7: the share of runs that go **left** from A, per episode.

    From A, *right* ends the episode (reward 0); *left* leads to B (reward 0), where each of
    ``n_b_actions`` actions ends it with a reward drawn from :math:`N(-0.1, 1)`. Left is
    worse (expected return -0.1), but Q-learning's :math:`\max_b Q(B, b)` over noisy
    estimates is biased upward, so it goes left far more often than the 5 % that
    :math:`\epsilon = 0.1` imposes. Double Q-learning (van Hasselt, 2010) keeps two tables,
    selects with one and evaluates with the other,

    .. math:: Q_1(s, a) \leftarrow Q_1(s, a) + \alpha\bigl[r + \gamma\, Q_2(s',
              \arg\max_{a'} Q_1(s', a')) - Q_1(s, a)\bigr]

    (or the same with 1 and 2 swapped, each with probability 1/2), behaving
    :math:`\epsilon`-greedily on :math:`Q_1 + Q_2`. Runs are vectorised (``n_runs``
    independent agents at once; :math:`\gamma = 1`, ties broken at random). Returns
    ``left`` (n_episodes,): the fraction of runs whose first action in episode ``k`` was
    left. Sutton & Barto (2018), section 6.7, figure 6.5 (10,000 runs).
    """
    rng = _checks.check_rng(rng, "maximization_bias")
    R, E, nb = (_checks.check_positive_int(v, n) for v, n in (
        (n_runs, "n_runs"), (n_episodes, "n_episodes"), (n_b_actions, "n_b_actions")))
    alpha, epsilon = _checks.check_unit(alpha, "alpha"), _checks.check_unit(epsilon, "epsilon")
    runs = np.arange(R)
    tables = 2 if double else 1
    QA = np.zeros((tables, R, 2))       # actions in A: 0 = left, 1 = right
    QB = np.zeros((tables, R, nb))

    def choose(Q):  # epsilon-greedy, ties at random, for every run at once: (R, k) -> (R,)
        noise = rng.random(Q.shape) * 1e-9 * (Q == Q.max(axis=1, keepdims=True))
        greedy = np.argmax(np.where(Q == Q.max(axis=1, keepdims=True), 1.0 + noise, 0.0), axis=1)
        explore = rng.random(R) < epsilon
        return np.where(explore, rng.integers(Q.shape[1], size=R), greedy)

    left = np.zeros(E)
    for k in range(E):
        a = choose(QA.sum(axis=0))
        left[k] = np.mean(a == 0)
        went = a == 0
        b = choose(QB.sum(axis=0))
        r = rng.normal(mean, std, size=R)
        which = rng.integers(tables, size=R)          # which table this episode updates
        other = (tables - 1) - which if double else which
        # A -> (right: terminal, target 0) or (left: B, target max / double estimate of B)
        best_b = np.argmax(QB[which, runs], axis=1)
        boot = QB[other, runs, best_b]
        target_a = np.where(went, boot, 0.0)
        QA[which, runs, a] += alpha * (target_a - QA[which, runs, a])
        # B -> terminal with reward r (only the runs that went left)
        which_b = rng.integers(tables, size=R)
        QB[which_b, runs, b] += alpha * (r - QB[which_b, runs, b]) * went
    return left
