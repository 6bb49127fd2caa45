r"""The shared layer of the deep learners (:mod:`rl101.dqn`, :mod:`rl101.pg`,
:mod:`rl101.ac`, :mod:`rl101.alphazero`).

One definition of each piece that more than one training loop needs, so that the unit tests
of a piece cover every loop that uses it:

* threads and seeding -- :func:`torch_threads`, :func:`torch_generator`;
* argument checks -- :func:`check_env`, :func:`check_non_negative_int`;
* networks -- :class:`QNetwork` (the seeded two-hidden-layer MLP), :func:`q_values`;
* replay -- :class:`Ring` (the one ring buffer: named arrays filled in a circle, sampled
  uniformly), :class:`Batch`, :class:`ReplayBuffer` (a ring of transitions; AlphaZero's
  training positions are another ring);
* target networks -- :func:`hard_update`, :func:`polyak_update`;
* observations -- :class:`OneHot`, :func:`observation_encoder`;
* evaluation and optimiser -- :func:`evaluate`, :func:`adam`;
* the history of a run -- :data:`HISTORY_DTYPE`;
* losses and sampling -- :func:`value_loss` (the critic's, one scale for every module),
  :func:`sample_categorical` (one action per row of logits, drawn with ``rng``).

Private to the reference learners: the grading kernel withholds it with them
(:data:`rl101.instructor.kernel_view.WITHHELD_MODULES`). The public names are re-exported by
the chapter modules (``dqn.QNetwork``, ``pg.value_loss``, ``ac.evaluate``, ...), which is
where notebooks and pages import them from.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks
from rl101._units import OneHot as _OneHotCode
from rl101._units import sample_index

__all__ = [
    "HISTORY_DTYPE",
    "MLP",
    "Batch",
    "OneHot",
    "QNetwork",
    "ReplayBuffer",
    "Ring",
    "Trained",
    "adam",
    "check_env",
    "check_non_negative_int",
    "evaluate",
    "hard_update",
    "init_linear_",
    "observation_encoder",
    "polyak_update",
    "q_values",
    "sample_categorical",
    "torch_generator",
    "torch_threads",
    "value_loss",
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
def init_linear_(module: nn.Module, generator: torch.Generator | None, *,
                 orthogonal: bool = False, out_gain: float = 1.0) -> None:
    r"""Draw the weights of every ``nn.Linear`` of ``module`` (in ``module.modules()`` order)
    from ``generator``, in place; the one weight initialisation of the deep learners.

    ``orthogonal=False``: PyTorch's default for ``nn.Linear``, weight then bias uniform in
    :math:`\pm 1/\sqrt{\text{fan-in}}` (drawn in the parameter's dtype);
    ``orthogonal=True``: orthogonal weights with gain :math:`\sqrt 2` in every layer but the
    last, ``out_gain`` in the last one, zero biases (the PPO implementations' detail: 0.01 for
    the policy's logits so that the first policy is near uniform, 1 for the value; Huang et
    al., 2022, detail 2).
    """
    layers = [m for m in module.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for i, layer in enumerate(layers):
            if orthogonal:
                gain = float(out_gain) if i == len(layers) - 1 else float(np.sqrt(2.0))
                nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
                layer.bias.zero_()
            else:
                bound = 1.0 / float(np.sqrt(layer.in_features))
                for p in (layer.weight, layer.bias):
                    p.copy_(torch.rand(p.shape, generator=generator, dtype=p.dtype)
                            * (2 * bound) - bound)


_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


class MLP(nn.Module):
    r"""The seeded MLP of the deep learners: ``in_dim -> h1 -> h2 -> out_dim`` (two hidden
    layers, ``tanh`` or ``relu``), its weights drawn from ``generator`` by
    :func:`init_linear_` (``orthogonal``, ``out_gain`` as there), so that the same seed builds
    the same network. ``hidden``: the width of both hidden layers (an int) or a pair.
    Shapes: (..., in_dim) -> (..., out_dim).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int | tuple[int, int] = 64, *,
                 activation: str = "tanh", orthogonal: bool = True, out_gain: float = 1.0,
                 generator: torch.Generator | None = None, dtype=torch.float32,
                 names: tuple[str, str] = ("in_dim", "out_dim")) -> None:
        super().__init__()
        h1, h2 = (hidden, hidden) if np.ndim(hidden) == 0 else tuple(hidden)
        for name, v in ((names[0], in_dim), (names[1], out_dim), ("hidden", h1),
                        ("hidden", h2)):
            _checks.check_positive_int(v, name)
        act = _ACTIVATIONS[_checks.check_kind(activation, tuple(_ACTIVATIONS), "activation")]
        # nn.Linear draws its default weights from torch's global generator: build the layers
        # inside fork_rng (the global state is restored), then draw ours from `generator`
        with torch.random.fork_rng(devices=[]):
            self.net = nn.Sequential(
                nn.Linear(in_dim, h1, dtype=dtype), act(),
                nn.Linear(h1, h2, dtype=dtype), act(),
                nn.Linear(h2, out_dim, dtype=dtype),
            )
        init_linear_(self, generator, orthogonal=orthogonal, out_gain=out_gain)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., in_dim) -> (..., out_dim)."""
        return self.net(x)


class QNetwork(MLP):
    r"""An MLP with two hidden layers: observation (..., obs_dim) -> action values (..., A).

    .. math:: Q(x, \cdot\,; \theta) = W_3\, \mathrm{relu}(W_2\, \mathrm{relu}(W_1 x + b_1)
              + b_2) + b_3

    One output per action, so that :math:`\max_a Q(x, a)` costs one forward pass (Mnih et
    al., 2015). ``hidden`` is the width of both hidden layers (an int) or a pair of widths.
    Weights are drawn as PyTorch's default for ``nn.Linear`` (uniform in
    :math:`\pm 1/\sqrt{\text{fan-in}}`), but from ``generator`` (a ``torch.Generator``), so
    that the same seed builds the same network (:class:`MLP` with ``relu``,
    ``orthogonal=False``).
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int | tuple[int, int] = 64, *,
                 generator: torch.Generator | None = None, dtype=torch.float32) -> None:
        super().__init__(obs_dim, n_actions, hidden, activation="relu", orthogonal=False,
                         generator=generator, dtype=dtype, names=("obs_dim", "n_actions"))
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)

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
class Ring:
    r"""A ring buffer: ``capacity`` rows of named numpy arrays, written in a circle (once
    full, each new row overwrites the oldest: FIFO) and sampled uniformly, with replacement,
    among the filled rows. The one circular memory of the deep learners: :class:`ReplayBuffer`
    (a transition per environment step) and :func:`rl101.alphazero.train`'s training
    positions (a batch of positions per iteration) are rings.

    ``fields``: name -> ``(shape, dtype)`` of one row; the array ``self.<name>`` has shape
    ``(capacity, *shape)``. ``pos`` is the slot the next row goes to, ``size`` the number of
    filled slots.
    """

    def __init__(self, capacity: int, **fields: tuple[tuple[int, ...], Any]) -> None:
        self.capacity = _checks.check_positive_int(capacity, "capacity")
        self.fields = tuple(fields)
        for name, (shape, dtype) in fields.items():
            setattr(self, name, np.zeros((self.capacity, *shape), dtype=dtype))
        self.pos = 0          # the slot that the next row goes to
        self.size = 0         # the number of filled slots

    def __len__(self) -> int:
        return self.size

    def _advance(self, k: int) -> int:
        """Claim the next ``k`` slots (``(first + arange(k)) % capacity``); returns
        ``first``."""
        first = self.pos
        self.pos = (first + k) % self.capacity
        self.size = min(self.size + k, self.capacity)
        return first

    def put(self, **rows: np.ndarray) -> np.ndarray:
        """Write ``k`` rows of every field (each array (k, *shape)) to the next ``k`` slots
        and return them (k,); with ``k`` above the capacity the last ``capacity`` rows stay."""
        if set(rows) != set(self.fields):
            raise ValueError(f"put needs the fields {', '.join(self.fields)}; got "
                             f"{', '.join(rows)}")
        k = len(next(iter(rows.values())))
        idx = (self._advance(k) + np.arange(k)) % self.capacity
        for name, values in rows.items():
            getattr(self, name)[idx] = values
        return idx

    def sample_slots(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """``batch_size`` filled slots (int64), uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        return rng.integers(self.size, size=batch_size)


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


class ReplayBuffer(Ring):
    r"""A replay memory :math:`\mathcal{D}` of capacity :math:`N` (Lin, 1992; Mnih et al.).

    :meth:`add` stores :math:`(x, a, r, x', \text{terminated})` in a circular array: once
    ``capacity`` transitions are stored, the oldest is overwritten (FIFO). :meth:`sample`
    draws ``batch_size`` slots uniformly, with replacement, among the **filled** ones, from
    ``rng``. Sampling at random breaks the correlation of consecutive transitions (the fourth
    deck: "the samples are not independent") and reuses each one many times.

    Shapes: ``obs`` and ``next_obs`` (obs_dim,); ``action`` int (or (act_dim,) floats when
    ``act_dim`` is given: continuous actions); ``reward`` float;
    ``terminated`` bool (a truncated step is stored with ``terminated=False``: it bootstraps).
    """

    def __init__(self, capacity: int, obs_dim: int, *, act_dim: int | None = None) -> None:
        capacity = _checks.check_positive_int(capacity, "capacity")
        self.obs_dim = _checks.check_positive_int(obs_dim, "obs_dim")
        # act_dim=None: one integer action per transition (a Discrete space); an int: a
        # float32 action vector (act_dim,) per transition (a Box space, as for SAC)
        self.act_dim = None if act_dim is None else _checks.check_positive_int(act_dim,
                                                                                "act_dim")
        action = ((), np.int64) if act_dim is None else ((self.act_dim,), np.float32)
        super().__init__(capacity, obs=((self.obs_dim,), np.float32),
                         next_obs=((self.obs_dim,), np.float32), action=action,
                         reward=((), np.float32), terminated=((), np.float32))

    def add(self, obs, action: int, reward: float, next_obs, terminated: bool) -> int:
        """Store one transition; returns the slot it went to."""
        i = self._advance(1)
        self.obs[i] = np.asarray(obs, dtype=np.float32).reshape(self.obs_dim)
        self.next_obs[i] = np.asarray(next_obs, dtype=np.float32).reshape(self.obs_dim)
        self.action[i] = int(action) if self.act_dim is None else \
            np.asarray(action, dtype=np.float32).reshape(self.act_dim)
        self.reward[i] = float(reward)
        self.terminated[i] = float(bool(terminated))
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
        return self._batch(self.sample_slots(n, rng))


# -------------------------------------------------------------------------------------------
# target networks
# -------------------------------------------------------------------------------------------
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
    targets, params = list(target_net.parameters()), list(q_net.parameters())
    if len(targets) != len(params):
        raise ValueError(f"polyak_update: the networks have {len(targets)} and {len(params)} "
                         f"parameter tensors")
    with torch.no_grad():
        # the same t * (1 - tau) + tau * p per tensor, in two calls for the whole network
        torch._foreach_mul_(targets, 1.0 - tau)
        torch._foreach_add_(targets, params, alpha=tau)


# -------------------------------------------------------------------------------------------
# observations
# -------------------------------------------------------------------------------------------
class OneHot(gym.ObservationWrapper):
    """A ``Discrete(n)`` observation ``s`` as the one-hot vector ``e_s`` (n,), float32: the
    environment wrapper of the one encoding :class:`rl101._units.OneHot` (``fa.OneHot``).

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
        self.encode = _OneHotCode(self.n, start=self.start, dtype=np.float32)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.n,), dtype=np.float32)

    def observation(self, observation) -> np.ndarray:
        """``e_{s - start}``: a ``Discrete(n, start=k)`` space's first state is slot 0."""
        return self.encode(int(observation))


def observation_encoder(space) -> tuple[Callable[[Any], np.ndarray], int]:
    """obs -> float32 vector, and its length, for a Box (flattened) or a Discrete space (one-hot);
    shared by the DQN, policy-gradient and actor-critic learners."""
    if isinstance(space, gym.spaces.Discrete):
        code = _OneHotCode(int(space.n), start=int(space.start), dtype=np.float32)
        return (lambda obs: code(int(obs))), code.n_features
    if isinstance(space, gym.spaces.Box):
        dim = int(np.prod(space.shape))
        return (lambda obs: np.asarray(obs, dtype=np.float32).reshape(dim)), dim
    raise TypeError(f"the deep learners need a Box or Discrete observation space; got {space}")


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


def adam(params, lr: float, eps: float = 1e-8) -> torch.optim.Adam:
    """Adam; its fused CPU kernel where this torch has one (the same update, about 20 % less
    time per gradient step on the small networks of the course)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, eps=eps, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr, eps=eps)


# -------------------------------------------------------------------------------------------
# losses and sampling
# -------------------------------------------------------------------------------------------
def _as(x, like: torch.Tensor) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(like.dtype)
    return torch.as_tensor(np.asarray(x), dtype=like.dtype)


def value_loss(value: torch.Tensor, target, old_value=None, *,
               clip: float | None = None) -> torch.Tensor:
    r"""The critic's loss, the mean squared error :math:`\frac1B\sum_j (G_j - V_w(x_j))^2`,
    or with **value clipping** (PPO's implementation detail; Huang et al., 2022, detail 9):

    .. math:: \frac1B\sum_j \max\bigl((G_j - V_j)^2,\ (G_j - V^\text{old}_j -
              \mathrm{clip}(V_j - V^\text{old}_j, -\epsilon, \epsilon))^2\bigr)

    The target :math:`G_j` (a return, an n-step or :math:`\lambda`-return) is a constant: no
    gradient flows into it. ``clip=None``: no clipping (``old_value`` unused). No factor 1/2:
    a loop that wants one sets its value coefficient (A2C's and PPO's ``value_coef = 0.5``).
    Shapes: (B,) each -> scalar.
    """
    target = _as(target, value).detach()
    if target.shape != value.shape:
        raise ValueError(f"target {tuple(target.shape)} must have the shape of value "
                         f"{tuple(value.shape)}")
    err = (target - value).pow(2)
    if clip is None:
        return err.mean()
    old = _as(old_value, value).detach()
    v_clipped = old + torch.clamp(value - old, -float(clip), float(clip))
    return torch.max(err, (target - v_clipped).pow(2)).mean()


def sample_categorical(logits: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
    r"""One action per row of ``logits`` (N, A) -> (N,) ints, :math:`a \sim
    \mathrm{softmax}(h)`, by inverting the CDF with one uniform draw of ``rng`` per row
    (:func:`rl101._units.sample_index`)."""
    p = torch.softmax(logits.detach(), dim=-1).double().numpy()
    return sample_index(p.reshape(-1, p.shape[-1]), rng)


# -------------------------------------------------------------------------------------------
# the result of every deep learner
# -------------------------------------------------------------------------------------------
#: how :class:`Trained` reads its acting network: action values, logits of a categorical
#: policy, a squashed Gaussian (SAC), a policy-value network over a game's moves (AlphaZero)
KINDS = ("q", "logits", "gaussian", "game")


def _alphazero():
    from rl101 import alphazero  # noqa: PLC0415 - alphazero imports this module

    return alphazero


class Trained(NamedTuple):
    r"""What every deep learner returns (:func:`rl101.dqn.dqn`, :func:`rl101.pg.reinforce`,
    the learners of :mod:`rl101.ac`, :func:`rl101.alphazero.train`): the trained networks, a
    structured history and the way to act with them -- one type for all (the design notes'
    contract: ``.act(obs)``, ``.history``, the networks).

    ``networks``: dict name -> ``nn.Module``, each also an attribute of its name; the first
    acts: ``q_net``, ``target_net`` (:func:`~rl101.dqn.dqn`), ``policy_net``, ``value_net``
    (:func:`~rl101.pg.reinforce`; ``None`` without a learned baseline), ``actor``, ``critic``
    (:mod:`rl101.ac`; for SAC the critic is the two Q-networks, a :class:`rl101.ac.TwinQ`), ``net``
    (AlphaZero); ``history``: structured
    ndarray, one row per episode with fields ``return``, ``length``, ``terminated``, ``step``
    (:data:`HISTORY_DTYPE`), or per iteration for AlphaZero
    (:data:`rl101.alphazero.HISTORY_DTYPE`); ``losses``: (n_updates,) the loss of each
    gradient step (empty where a learner does not record it); ``encode``: obs -> float32
    vector (``None`` for a game); ``info``: a dict (``steps``, ``updates``, ``seconds``,
    ``evaluations`` as (step, value) pairs, per-algorithm entries); ``kind``: one of
    :data:`KINDS`; ``game``: the game (AlphaZero), else ``None``.
    """

    networks: dict
    history: np.ndarray
    losses: np.ndarray
    encode: Callable[[Any], np.ndarray] | None
    info: dict
    kind: str = "logits"
    game: Any = None

    def __getattr__(self, name: str):
        # the networks by name: trained.q_net, trained.actor, trained.net, ...
        networks = tuple.__getitem__(self, 0)
        if isinstance(networks, dict) and name in networks:
            return networks[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r} (networks: "
                             f"{', '.join(networks) if isinstance(networks, dict) else '-'})")

    # -- reading the networks ---------------------------------------------------------------
    def _acting(self) -> nn.Module:
        return next(iter(self.networks.values()))

    def _x(self, obs) -> torch.Tensor:
        x = torch.as_tensor(self.encode(obs))
        p = next(self._acting().parameters())
        return x.to(p.dtype).unsqueeze(0)

    def _need(self, *kinds: str, what: str) -> None:
        if self.kind not in kinds:
            raise ValueError(f"{what} needs a learner of kind {' or '.join(kinds)}; this one "
                             f"is {self.kind!r}")

    def _state(self, obs):
        """A game state ``(mine, theirs)`` from itself or a canonical board (GameEnv's
        observation)."""
        if isinstance(obs, tuple):
            return obs
        board = np.asarray(obs)
        bits = self.game._cell_bits.reshape(self.game.rows, self.game.cols)
        mine = int(sum(1 << int(b) for b in bits[board == 1]))
        theirs = int(sum(1 << int(b) for b in bits[board == -1]))
        return (mine, theirs)

    def q(self, obs) -> np.ndarray:
        """Action values (A,) of one observation, float64 (kind ``"q"``)."""
        self._need("q", what="q()")
        return q_values(self._acting(), self.encode(obs))

    def greedy_table(self, n_states: int) -> tuple[np.ndarray, np.ndarray]:
        """For a ``Discrete`` observation space: ``(Q (S, A), pi (S,))`` over all states."""
        self._need("q", what="greedy_table()")
        Q = q_values(self._acting(), np.stack([self.encode(s) for s in range(n_states)]))
        return Q, Q.argmax(axis=1)

    def probs(self, obs) -> np.ndarray:
        r""":math:`\pi(\cdot \mid x)` (A,), float64: the softmax of the logits (kind
        ``"logits"``), or the network's move probabilities over the legal moves (``"game"``)."""
        self._need("logits", "game", what="probs()")
        if self.kind == "game":
            state = self._state(obs)
            ev = _alphazero().network_evaluator(self._acting(), self.game)
            p = ev(np.array([state], dtype=np.int64))[0][0] * self.game.legal_mask(state)
            return p / p.sum()
        with torch.no_grad():
            return torch.softmax(self._acting()(self._x(obs))[0].double(), -1).numpy()

    def policy(self, obs) -> np.ndarray:
        """The move probabilities (A,) (:meth:`probs`)."""
        return self.probs(obs)

    def value(self, obs) -> float:
        """The learned state value: the critic or the learned baseline :math:`V(x)`, or the
        value head of a policy-value network (for the player to move)."""
        self._need("logits", "game", what="value()")
        if self.kind == "game":
            state = self._state(obs)
            ev = _alphazero().network_evaluator(self._acting(), self.game)
            return float(ev(np.array([state], dtype=np.int64))[1][0])
        critic = list(self.networks.values())[1]
        if critic is None:
            raise ValueError("this learner has no value network (baseline=False)")
        with torch.no_grad():
            return float(critic(self._x(obs))[0, 0])

    def act(self, obs):
        r"""The greedy action: :math:`\arg\max_a Q(x, a)` (``"q"``), the argmax of the logits
        (``"logits"``), lowest index among ties, as an int; the squashed mean, a float32 array
        (``"gaussian"``, SAC); the legal move of highest prior, no search (``"game"``)."""
        if self.kind == "q":
            return int(np.argmax(self.q(obs)))
        if self.kind == "game":
            return int(np.argmax(self.probs(obs)))
        with torch.no_grad():
            if self.kind == "gaussian":
                return self._acting().greedy(self._x(obs))[0].numpy()
            return int(self._acting()(self._x(obs))[0].argmax())

    def search_move(self, obs, n_simulations: int = 100, c_puct: float | None = None) -> int:
        """The most visited move of a search guided by the network, no noise (``"game"``)."""
        self._need("game", what="search_move()")
        az = _alphazero()
        state = self._state(obs)
        N, _ = az.mcts_search(self.game, state, n_simulations=n_simulations,
                              evaluate=az.network_evaluator(self._acting(), self.game),
                              c_puct=self.info["c_puct"] if c_puct is None else c_puct)
        return az._most_visited(self.game, state, N)
