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
  :class:`Trained`;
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
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks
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

#: One row per episode: undiscounted return, length, whether it ended in a terminal state
#: (``False`` when a time limit cut it), and the global step count at which it ended.
HISTORY_DTYPE = np.dtype([("return", np.float64), ("length", np.int64), ("terminated", bool),
                          ("step", np.int64)])


# -------------------------------------------------------------------------------------------
# threads and seeding
# -------------------------------------------------------------------------------------------
@contextmanager
def torch_threads(n: int | None = 1) -> Iterator[None]:
    """Run the body with ``torch.set_num_threads(n)``, then restore the previous value.

    Small networks on a shared CPU train faster on one thread than on several (the threads'
    synchronisation costs more than they save), and one thread makes runs reproducible.
    ``n=None`` leaves the setting alone.
    """
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def torch_generator(rng: np.random.Generator) -> torch.Generator:
    """A torch generator seeded from ``rng`` (never the global ``torch.manual_seed``); every
    torch learner of the course (chapters 8-10) draws its initial weights and minibatches from
    one."""
    g = torch.Generator()
    g.manual_seed(int(rng.integers(2**63)))
    return g


def check_env(env, who: str, *, discrete: bool) -> None:
    """The deep learners' one environment check (the error rule of :mod:`rl101._checks`):
    not a ``gymnasium.Env``, or an action space of the wrong kind (``Discrete`` when
    ``discrete``, else ``Box``), is a ``TypeError``."""
    if not isinstance(env, gym.Env):
        raise TypeError(f"{who} needs a gymnasium.Env; got {type(env).__name__}")
    space = env.action_space
    kind = gym.spaces.Discrete if discrete else gym.spaces.Box
    if not isinstance(space, kind):
        raise TypeError(f"{who} needs a {'Discrete' if discrete else 'Box (continuous)'} "
                        f"action space; got {space}")
    if discrete and int(space.start) != 0:
        raise ValueError(f"{who} needs a Discrete action space that starts at 0; got {space}")


def check_non_negative_int(n, name: str, who: str | None = None) -> int:
    """A count that may be 0 (``learning_starts``): an integer (TypeError) >= 0 (ValueError)."""
    if not _checks.is_int(n):
        raise TypeError(f"{who + ': ' if who else ''}{name} must be a non-negative integer; "
                        f"got {n!r}")
    if n < 0:
        raise ValueError(f"{who + ': ' if who else ''}{name} must be a non-negative integer; "
                         f"got {n!r}")
    return int(n)


# -------------------------------------------------------------------------------------------
# the network
# -------------------------------------------------------------------------------------------
class QNetwork(nn.Module):
    r"""An MLP with two hidden layers: observation (..., obs_dim) -> action values (..., A).

    .. math:: Q(x, \cdot\,; \theta) = W_3\, \mathrm{relu}(W_2\, \mathrm{relu}(W_1 x + b_1)
              + b_2) + b_3

    One output per action, so that :math:`\max_a Q(x, a)` costs one forward pass (Mnih et
    al., 2015). ``hidden`` is the width of both hidden layers (an int) or a pair of widths.
    Weights are drawn as PyTorch's default for ``nn.Linear`` (uniform in
    :math:`\pm 1/\sqrt{\text{fan-in}}`), but from ``generator`` (a ``torch.Generator``), so
    that the same seed builds the same network.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int | tuple[int, int] = 64, *,
                 generator: torch.Generator | None = None, dtype=torch.float32) -> None:
        super().__init__()
        h1, h2 = (hidden, hidden) if np.ndim(hidden) == 0 else tuple(hidden)
        for name, v in (("obs_dim", obs_dim), ("n_actions", n_actions), ("hidden", h1),
                        ("hidden", h2)):
            _checks.check_positive_int(v, name)
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        # nn.Linear draws its default weights from torch's global generator: build the layers
        # inside fork_rng (the global state is restored), then draw ours from `generator`
        with torch.random.fork_rng(devices=[]):
            self.net = nn.Sequential(
                nn.Linear(obs_dim, h1, dtype=dtype), nn.ReLU(),
                nn.Linear(h1, h2, dtype=dtype), nn.ReLU(),
                nn.Linear(h2, n_actions, dtype=dtype),
            )
        with torch.no_grad():
            for layer in self.net:
                if isinstance(layer, nn.Linear):
                    bound = 1.0 / float(np.sqrt(layer.in_features))
                    for p in (layer.weight, layer.bias):
                        p.copy_(torch.rand(p.shape, generator=generator, dtype=dtype)
                                * (2 * bound) - bound)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., obs_dim) -> (..., n_actions)."""
        return self.net(obs)


def q_values(q_net: nn.Module, obs) -> np.ndarray:
    """The action values of one observation (obs_dim,) -> (A,), or a batch (B, obs_dim) ->
    (B, A), as a float64 numpy array (no gradient)."""
    p = next(q_net.parameters())
    with torch.no_grad():
        x = torch.as_tensor(np.asarray(obs), dtype=p.dtype)
        return q_net(x).double().numpy()


# -------------------------------------------------------------------------------------------
# replay memories
# -------------------------------------------------------------------------------------------
class Batch(NamedTuple):
    """A minibatch of ``B`` transitions, numpy arrays.

    ``obs`` (B, obs_dim) float32, ``action`` (B,) int64, ``reward`` (B,) float32,
    ``next_obs`` (B, obs_dim) float32, ``terminated`` (B,) float32 (1.0 where the next
    state is terminal: no bootstrap), ``index`` (B,) int64 (the slots sampled) and ``weight``
    (B,) float32 (importance weights; all ones for uniform replay).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    index: np.ndarray
    weight: np.ndarray


class ReplayBuffer:
    r"""A replay memory :math:`\mathcal{D}` of capacity :math:`N` (Lin, 1992; Mnih et al.).

    :meth:`add` stores :math:`(x, a, r, x', \text{terminated})` in a circular array: once
    ``capacity`` transitions are stored, the oldest is overwritten (FIFO). :meth:`sample`
    draws ``batch_size`` slots uniformly, with replacement, among the **filled** ones, from
    ``rng``. Sampling at random breaks the correlation of consecutive transitions (the fourth
    deck: "the samples are not independent") and reuses each one many times.

    Shapes: ``obs`` and ``next_obs`` (obs_dim,); ``action`` int; ``reward`` float;
    ``terminated`` bool (a truncated step is stored with ``terminated=False``: it bootstraps).
    """

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.capacity = _checks.check_positive_int(capacity, "capacity")
        self.obs_dim = _checks.check_positive_int(obs_dim, "obs_dim")
        self.obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.action = np.zeros(self.capacity, dtype=np.int64)
        self.reward = np.zeros(self.capacity, dtype=np.float32)
        self.terminated = np.zeros(self.capacity, dtype=np.float32)
        self.pos = 0          # the slot that the next transition goes to
        self.size = 0         # the number of filled slots

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action: int, reward: float, next_obs, terminated: bool) -> int:
        """Store one transition; returns the slot it went to."""
        i = self.pos
        self.obs[i] = np.asarray(obs, dtype=np.float32).reshape(self.obs_dim)
        self.next_obs[i] = np.asarray(next_obs, dtype=np.float32).reshape(self.obs_dim)
        self.action[i] = int(action)
        self.reward[i] = float(reward)
        self.terminated[i] = float(bool(terminated))
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def _batch(self, idx: np.ndarray, weight: np.ndarray | None = None) -> Batch:
        w = np.ones(len(idx), dtype=np.float32) if weight is None else weight.astype(np.float32)
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx],
                     self.terminated[idx], idx, w)

    def _check_sample(self, batch_size: int, rng) -> int:
        _checks.check_rng(rng, "ReplayBuffer.sample")
        n = _checks.check_positive_int(batch_size, "batch_size")
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return n

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly (with replacement) among the filled
        slots."""
        n = self._check_sample(batch_size, rng)
        return self._batch(rng.integers(self.size, size=n))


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
             double: bool = False, loss: str = "huber", weight=None) -> torch.Tensor:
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
    """
    loss = _checks.check_kind(loss, _LOSSES, "loss")
    q_taken, y = q_and_targets(q_net, target_net, batch, gamma, double=double)
    return regression_loss(q_taken, y, loss=loss, weight=weight)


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


def hard_update(target_net: nn.Module, q_net: nn.Module) -> None:
    r"""Every C steps, :math:`\theta^- \leftarrow \theta`: copy the **values** of ``q_net``'s
    parameters into ``target_net`` (not an alias: later updates of ``q_net`` leave the target
    unchanged)."""
    with torch.no_grad():
        for t, p in zip(target_net.parameters(), q_net.parameters(), strict=True):
            t.copy_(p)


def polyak_update(target_net: nn.Module, q_net: nn.Module, tau: float) -> None:
    r"""A soft update, :math:`\theta^- \leftarrow \xi\, \theta + (1 - \xi)\, \theta^-`
    (Lillicrap et al., 2016), with the Polyak rate :math:`\xi` = ``tau``; ``tau = 1`` is
    :func:`hard_update`."""
    tau = _checks.check_unit(tau, "tau")
    with torch.no_grad():
        for t, p in zip(target_net.parameters(), q_net.parameters(), strict=True):
            t.mul_(1.0 - tau).add_(p, alpha=tau)


# -------------------------------------------------------------------------------------------
# observations
# -------------------------------------------------------------------------------------------
class OneHot(gym.ObservationWrapper):
    """A ``Discrete(n)`` observation ``s`` as the one-hot vector ``e_s`` (n,), float32.

    With one-hot inputs a linear network is a table; an MLP on them can still represent any
    table, so :func:`dqn` on a gridworld or FrozenLake can be checked against value iteration.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, gym.spaces.Discrete):
            raise ValueError(f"OneHot needs a Discrete observation space; got "
                             f"{env.observation_space}")
        self.n = int(env.observation_space.n)
        self.start = int(env.observation_space.start)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.n,), dtype=np.float32)

    def observation(self, observation) -> np.ndarray:
        """``e_{s - start}``: a ``Discrete(n, start=k)`` space's first state is slot 0."""
        x = np.zeros(self.n, dtype=np.float32)
        x[int(observation) - self.start] = 1.0
        return x


def observation_encoder(space) -> tuple[Callable[[Any], np.ndarray], int]:
    """obs -> float32 vector, and its length, for a Box (flattened) or a Discrete space (one-hot);
    shared by the DQN, policy-gradient and actor-critic learners."""
    if isinstance(space, gym.spaces.Discrete):
        n, start = int(space.n), int(space.start)

        def one_hot(obs):
            x = np.zeros(n, dtype=np.float32)
            x[int(obs) - start] = 1.0
            return x
        return one_hot, n
    if isinstance(space, gym.spaces.Box):
        dim = int(np.prod(space.shape))
        return (lambda obs: np.asarray(obs, dtype=np.float32).reshape(dim)), dim
    raise TypeError(f"the deep learners need a Box or Discrete observation space; got {space}")


# -------------------------------------------------------------------------------------------
# the result
# -------------------------------------------------------------------------------------------
class Trained(NamedTuple):
    """What :func:`dqn` returns.

    ``q_net`` and ``target_net`` : the trained online network and the target network;
    ``history`` : structured ndarray (n_episodes,) with fields ``return``, ``length``,
    ``terminated`` and ``step`` (the global step at which the episode ended; an episode still
    running when ``n_steps`` ran out is not recorded); ``losses`` : (n_updates,) the loss of
    each gradient step; ``encode`` : the observation encoder (obs -> float32 vector; one-hot
    for a ``Discrete`` space); ``info`` : a dict (``steps``, ``updates``, ``seconds``,
    ``evaluations``: the callback's returned values as (step, value) pairs).
    """

    q_net: QNetwork
    target_net: QNetwork
    history: np.ndarray
    losses: np.ndarray
    encode: Callable[[Any], np.ndarray]
    info: dict

    def q(self, obs) -> np.ndarray:
        """Action values (A,) of one observation, float64."""
        return q_values(self.q_net, self.encode(obs))

    def act(self, obs) -> int:
        """The greedy action :math:`\\arg\\max_a Q(x, a; \\theta)` (lowest index among ties)."""
        return int(np.argmax(self.q(obs)))

    def greedy_table(self, n_states: int) -> np.ndarray:
        """For a ``Discrete`` observation space: ``(Q (S, A), pi (S,))`` over all states."""
        Q = q_values(self.q_net, np.stack([self.encode(s) for s in range(n_states)]))
        return Q, Q.argmax(axis=1)


# -------------------------------------------------------------------------------------------
# evaluation
# -------------------------------------------------------------------------------------------
def evaluate(env: gym.Env, act: Callable[[Any], int], *, n_episodes: int = 10,
             seed: int | None = None, max_steps: int = 100_000) -> np.ndarray:
    """The undiscounted returns (n_episodes,) of the policy ``act`` (obs -> action) on
    ``env``; the first reset is seeded with ``seed``."""
    out = np.zeros(_checks.check_positive_int(n_episodes, "n_episodes"))
    for k in range(len(out)):
        obs, _ = env.reset(seed=seed if k == 0 else None)
        for _ in range(max_steps):
            obs, r, term, trunc, _ = env.step(act(obs))
            out[k] += float(r)
            if term or trunc:
                break
    return out


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam; its fused CPU kernel where this torch has one (the same update, about 20 % less
    time per gradient step on the small networks of the course)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


# -------------------------------------------------------------------------------------------
# the learner
# -------------------------------------------------------------------------------------------
def dqn(
    env: gym.Env,
    *,
    n_steps: int,
    rng: np.random.Generator,
    double: bool = False,
    gamma: float = 0.99,
    hidden: int | tuple[int, int] = 256,
    lr: float = 2.3e-3,
    batch_size: int = 64,
    buffer_size: int = 100_000,
    learning_starts: int = 1000,
    train_freq: int = 256,
    gradient_steps: int = 128,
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
    the first 16 % of the run.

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
        Double DQN targets (:func:`double_dqn_targets`).
    gamma : float
        Discount factor in [0, 1].
    hidden : int or (int, int)
        Widths of the two hidden layers.
    lr : float
        Adam's learning rate.
    batch_size : int
        Minibatch size :math:`B`.
    buffer_size : int
        Replay capacity :math:`N` (FIFO).
    learning_starts : int
        Environment steps of experience collected before the first gradient step.
    train_freq, gradient_steps : int
        ``gradient_steps`` gradient steps every ``train_freq`` environment steps
        (CleanRL: 1 every 10; the zoo: 128 every 256).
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

    Returns
    -------
    Trained

    Raises
    ------
    TypeError
        ``env`` not a gymnasium.Env, non-discrete actions, ``rng`` not a Generator, a count
        that is not an integer, a callback that is not callable.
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
    _checks.check_positive(lr, "lr", "dqn")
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
    n_actions = int(env.action_space.n)
    encode, obs_dim = observation_encoder(env.observation_space)

    with torch_threads(threads):
        # -- the networks: theta, and theta^- = theta (a copy) -------------------------------
        q_net = QNetwork(obs_dim, n_actions, hidden, generator=torch_generator(rng))
        target_net = copy.deepcopy(q_net)
        for p in target_net.parameters():
            p.requires_grad_(False)
        optimizer = _adam(q_net.parameters(), lr)
        memory = (PrioritizedReplayBuffer(buffer_size, obs_dim, alpha=priority_alpha)
                  if prioritized else ReplayBuffer(buffer_size, obs_dim))

        history, losses, evaluations = [], [], []
        start = time.perf_counter()

        def snapshot(step: int) -> Trained:
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start}
            return Trained(q_net, target_net, np.array(history, dtype=HISTORY_DTYPE),
                           np.array(losses), encode, info)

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
                for _ in range(gradient_steps):
                    if prioritized:
                        batch = memory.sample(batch_size, rng, beta=beta_s(step))
                    else:
                        batch = memory.sample(batch_size, rng)
                    # the loss of dqn_loss, in two halves: the TD errors feed the priorities
                    q_taken, y = q_and_targets(q_net, target_net, batch, gamma, double=double)
                    value = regression_loss(q_taken, y, loss=loss,
                                            weight=batch.weight if prioritized else None)
                    if prioritized:
                        memory.update_priorities(batch.index, (y - q_taken).detach().numpy())
                    optimizer.zero_grad()
                    value.backward()
                    if max_grad_norm is not None:
                        nn.utils.clip_grad_norm_(q_net.parameters(), max_grad_norm)
                    optimizer.step()
                    losses.append(value.item())

            # -- the target network: every C steps ------------------------------------------
            if (step + 1) % target_update == 0:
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
        return snapshot(step + 1)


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
