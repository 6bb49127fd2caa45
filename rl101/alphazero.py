r"""AlphaZero: Monte Carlo tree search with PUCT, a policy-value network, and self-play.

The pieces, in the order of chapter 11 (the games are :mod:`rl101.envs.games`):

* :func:`puct_scores` -- the Lecture 13 deck's selection rule
  :math:`Q(x, a) + c_\text{puct}\, p(x, a) \sqrt{\sum_b N(x, b)} / (1 + N(x, a))`, illegal moves
  masked; :func:`select_action` applies it (the rule at an unvisited node included);
* :func:`backup` -- the negamax backup along a path: :math:`N \mathrel{+}= 1`,
  :math:`W \mathrel{+}= \pm v` with the sign alternating per ply, :math:`Q = W / N` (the deck's
  running mean);
* :func:`visit_policy` -- play by visit counts with a temperature, :math:`\pi(a) \propto
  N(a)^{1/\tau}` (:math:`\tau \to 0`: the argmax, ties uniform);
* :func:`dirichlet_noise` -- the root's exploration noise :math:`(1 - \epsilon) P + \epsilon
  \eta`, :math:`\eta \sim \mathrm{Dir}(\nu)` over the legal moves (:math:`\nu` = ``alpha``);
* :func:`mcts_python` -- a straightforward search with one Python object per node (the
  readable reference, and the speed baseline); with ``rollout=True`` it is the **pure MCTS**
  the chapter starts from (a uniform prior, leaves valued by random playouts);
* :class:`BatchMCTS` -- the same search on preallocated node arrays, many trees in lockstep:
  one network call evaluates the leaves of every tree (self-play plays many games at once);
* :class:`PolicyValueNet`, :func:`alphazero_loss` (the deck's
  :math:`(z - v)^2 - \pi^\top \log p + c \lVert\theta\rVert^2`), :func:`self_play` (the
  :math:`(s, \pi, z)` triples, :math:`z` from each mover's point of view) and :func:`train`;
* players for :func:`rl101.envs.games.play_match` and the evaluations
  (:func:`policy_player`, :func:`mcts_player`, :func:`versus_perfect`, :func:`match`).

Conventions: a search runs from the point of view of the player to move at each node (the
states of :mod:`rl101.envs.games` are canonical); a leaf's value :math:`v` is for the player to
move **at the leaf**; an edge never visited has :math:`Q = 0`. Unlike the deck's "exploration
by rollouts", AlphaZero does not roll out: a new leaf is expanded and evaluated by the network,
:math:`(p, v) = f_\theta(s)`.

References: Silver et al. (2017, 2018), *Mastering the game of Go without human knowledge*,
*A general reinforcement learning algorithm that masters chess, shogi and Go through self-play*;
Rosin (2011) for PUCB; Browne et al. (2012), *A survey of MCTS methods*; Sutton & Barto
(2018), section 8.11 (MCTS) and 16.6 (AlphaGo, AlphaGo Zero).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, NamedTuple

import numpy as np
import torch
from torch import nn

from rl101.envs import games as _games

__all__ = [
    "puct_scores", "select_action", "backup", "visit_policy", "dirichlet_noise",
    "uniform_evaluator", "rollout_evaluator", "network_evaluator", "mcts_python", "BatchMCTS",
    "mcts_search", "PolicyValueNet", "alphazero_loss", "loss_terms", "self_play", "Trained",
    "train", "policy_player", "mcts_player", "versus_perfect", "match", "arena",
    "HISTORY_DTYPE",
]


# -- the search's rules ----------------------------------------------------------------------
def puct_scores(Q, N, P, c_puct: float, legal=None) -> np.ndarray:
    r"""The PUCT score of every move of one node (or a batch of nodes, the moves last):

    .. math:: Q(x, a) + c_\text{puct}\, p(x, a)\, \frac{\sqrt{\sum_b N(x, b)}}{1 + N(x, a)}

    as the Lecture 13 deck gives it (Silver et al., 2017). ``Q``, ``N``, ``P``: ``(..., A)``;
    ``legal``: bool ``(..., A)`` or ``None`` (all legal); illegal moves score ``-inf``.

    At a node never visited, :math:`\sum_b N = 0`: the exploration term is 0 and every legal
    move scores its :math:`Q = 0`; :func:`select_action` then follows the prior.

    Example (the chapter's): ``Q = [0.5, 0, 0]``, ``N = [2, 1, 0]``, ``P = [0.2, 0.3, 0.5]``,
    ``c_puct = 1`` give ``[0.5 + 0.2 sqrt(3)/3, 0.3 sqrt(3)/2, 0.5 sqrt(3)]``
    ``= [0.615, 0.260, 0.866]``.
    """
    Q = np.asarray(Q, dtype=float)
    N = np.asarray(N, dtype=float)
    P = np.asarray(P, dtype=float)
    if not Q.shape == N.shape == P.shape:
        raise ValueError(f"Q, N and P must have the same shape, got {Q.shape}, {N.shape}, "
                         f"{P.shape}")
    if np.any(N < 0):
        raise ValueError("visit counts N must be >= 0")
    total = N.sum(axis=-1, keepdims=True)
    scores = Q + c_puct * P * np.sqrt(total) / (1.0 + N)
    if legal is not None:
        scores = np.where(np.asarray(legal, dtype=bool), scores, -np.inf)
    return scores


def select_action(Q, N, P, c_puct: float, legal=None) -> int:
    """The move PUCT selects at one node: the argmax of :func:`puct_scores`, lowest index
    among ties; at a node never visited (all ``N = 0``), the legal move of highest prior.

    Raises ``ValueError`` if no move is legal.
    """
    N = np.asarray(N, dtype=float)
    P = np.asarray(P, dtype=float)
    legal = np.ones(N.shape, dtype=bool) if legal is None else np.asarray(legal, dtype=bool)
    if not legal.any():
        raise ValueError("no legal move at this node")
    if N.sum() == 0:
        return int(np.argmax(np.where(legal, P, -np.inf)))
    return int(np.argmax(puct_scores(Q, N, P, c_puct, legal)))


def backup(N: np.ndarray, W: np.ndarray, path, value: float) -> None:
    r"""The negamax backup, in place: for every edge ``(node, a)`` of ``path`` (root first),
    :math:`N(x, a) \mathrel{+}= 1` and :math:`W(x, a) \mathrel{+}= \sigma\, v`, where ``value``
    :math:`v` is the leaf's value **for the player to move at the leaf** and
    :math:`\sigma = -1` on the last edge (its mover is the leaf mover's opponent), alternating
    per ply up to the root. Then :math:`Q = W / N` is the running mean of the deck,
    :math:`Q \leftarrow Q + (v - Q) / N`.

    ``N``, ``W``: ``(n_nodes, A)`` arrays; ``path``: ``[(node, action), ...]``.
    """
    sign = -1.0
    for node, a in reversed(list(path)):
        N[node, a] += 1
        W[node, a] += sign * value
        sign = -sign


def visit_policy(N, tau: float) -> np.ndarray:
    r"""The move probabilities of visit counts ``N`` (``(..., A)``) at temperature ``tau``:

    .. math:: \pi(a) = \frac{N(a)^{1/\tau}}{\sum_b N(b)^{1/\tau}},

    computed as :math:`\exp((\log N(a) - \log \max_b N(b)) / \tau)`, normalised, so that large
    counts and small temperatures do not overflow. ``tau = 0`` is the limit: uniform over the
    most visited moves. ``ValueError`` for negative ``tau``, negative counts, or a row with no
    visit.
    """
    N = np.asarray(N, dtype=float)
    if tau < 0:
        raise ValueError(f"the temperature tau must be >= 0, got {tau}")
    if np.any(N < 0):
        raise ValueError("visit counts must be >= 0")
    top = N.max(axis=-1, keepdims=True)
    if np.any(top <= 0):
        raise ValueError("a node without any visit has no visit-count policy")
    if tau == 0:
        pi = (N == top).astype(float)
    else:
        with np.errstate(divide="ignore"):
            pi = np.exp((np.log(N) - np.log(top)) / tau)
    return pi / pi.sum(axis=-1, keepdims=True)


def dirichlet_noise(P, legal, alpha: float, epsilon: float,
                    rng: np.random.Generator) -> np.ndarray:
    r"""The root's exploration noise: :math:`(1 - \epsilon) P + \epsilon \eta`,
    :math:`\eta \sim \mathrm{Dir}(\nu, \dots, \nu)` (:math:`\nu` = ``alpha``) over the legal
    moves (0 elsewhere).

    ``P``, ``legal``: ``(..., A)``. AlphaZero: :math:`\epsilon = 0.25`, :math:`\alpha` = 0.3
    (chess), 0.03 (Go), about 10 / (typical number of legal moves).
    """
    P = np.asarray(P, dtype=float)
    legal = np.asarray(legal, dtype=bool)
    g = rng.gamma(alpha, size=P.shape) * legal  # independent gammas, normalised: Dirichlet
    g = g / np.maximum(g.sum(axis=-1, keepdims=True), 1e-300)
    return (1.0 - epsilon) * P + epsilon * g


# -- leaf evaluators: states (L, 2) -> (priors (L, A), values (L,)) ---------------------------
def uniform_evaluator(game: _games.Game) -> Callable:
    """A uniform prior and the value 0 at every non-terminal leaf (search alone)."""
    A = game.n_actions

    def evaluate(states):
        n = len(states)
        return np.ones((n, A)), np.zeros(n)

    return evaluate


def rollout_evaluator(game: _games.Game, rng: np.random.Generator) -> Callable:
    """A uniform prior and the outcome of one uniformly random playout per leaf, for the
    player to move at the leaf (pure MCTS). The playouts of all leaves run at once."""
    A = game.n_actions

    def evaluate(states):
        states = np.asarray(states, dtype=np.int64)
        n = len(states)
        value = np.zeros(n)
        sign = np.ones(n)  # +1 while the leaf's mover is to move
        s = states.copy()
        live = np.ones(n, dtype=bool)
        while live.any():
            idx = np.flatnonzero(live)
            done, v = game.terminal_batch(s[idx])
            value[idx[done]] = sign[idx[done]] * v[done]
            live[idx[done]] = False
            idx = idx[~done]
            if len(idx) == 0:
                break
            legal = game.legal_batch(s[idx])
            # a uniformly random legal move: the argmax of uniform noise over the legal ones
            a = np.argmax(np.where(legal, rng.random(legal.shape), -1.0), axis=1)
            s[idx] = game.play_batch(s[idx], a)
            sign[idx] = -sign[idx]
        return np.ones((n, A)), value

    return evaluate


def network_evaluator(net: PolicyValueNet, game: _games.Game) -> Callable:
    """The network's ``(p, v) = f_theta(s)`` for a batch of states (no gradient)."""

    def evaluate(states):
        x = torch.as_tensor(game.encode_batch(states))
        with torch.no_grad():
            logits, v = net(x)
        p = torch.softmax(logits.double(), dim=1).numpy()
        return p, v.double().numpy()

    return evaluate


# -- the straightforward search -------------------------------------------------------------
class _Node:
    __slots__ = ("state", "moves", "N", "W", "P", "children", "terminal", "value")

    def __init__(self, game, state):
        self.state = state
        self.value = game.terminal_value(state)
        self.terminal = self.value is not None
        self.moves = [] if self.terminal else game.legal_moves(state)
        self.N = [0] * len(self.moves)
        self.W = [0.0] * len(self.moves)
        self.P = [0.0] * len(self.moves)
        self.children = [None] * len(self.moves)


def _expand(node, evaluate, rollout_rng, game):
    """Set the node's prior; return its value for its mover."""
    if node.terminal:
        return node.value
    if evaluate is None:  # uniform prior
        k = len(node.moves)
        node.P = [1.0 / k] * k
        if rollout_rng is None:
            return 0.0
        s, sign = node.state, 1.0  # one random playout
        while True:
            v = game.terminal_value(s)
            if v is not None:
                return sign * v
            m = game.legal_moves(s)
            s = game.play(s, m[rollout_rng.integers(len(m))])
            sign = -sign
    p, v = evaluate(np.array([node.state], dtype=np.int64))
    pr = [float(p[0][a]) for a in node.moves]
    total = sum(pr)
    node.P = [x / total for x in pr]
    return float(v[0])


def mcts_python(game: _games.Game, state, *, n_simulations: int, c_puct: float = 1.5,
                rng: np.random.Generator | None = None, rollout: bool = False,
                evaluate: Callable | None = None, return_q: bool = False):
    r"""MCTS with PUCT, written plainly: one :class:`_Node` object per node, Python lists.

    Each simulation **selects** moves by :func:`select_action`'s rule from the root down to a
    new leaf (or a terminal node), **expands** and **evaluates** it (``evaluate``: the
    network's :math:`(p, v)`; ``None``: a uniform prior, and with ``rollout=True`` the value of
    one random playout drawn from ``rng``, else 0), and **backs up** the value with the sign
    alternating per ply (:func:`backup`). Returns the root's visit counts ``(A,)`` (they sum to
    ``n_simulations``), and with ``return_q`` also the root's ``Q (A,)``.

    The same rules, in the same order, as :class:`BatchMCTS`: with the same evaluator both
    give the same visit counts.
    """
    if game.terminal_value(state) is not None:
        raise ValueError("the game is over at the root: nothing to search")
    if rollout and rng is None:
        raise ValueError("rollouts need rng")
    root = _Node(game, state)
    _expand(root, evaluate, None, game)  # the root's prior; its value is not needed
    sqrt = math.sqrt
    for _ in range(n_simulations):
        node, path = root, []
        while True:
            total = sum(node.N)
            if total == 0:
                best = max(range(len(node.moves)), key=node.P.__getitem__)
            else:
                best, best_score = 0, -math.inf
                root_total = sqrt(total)
                for i in range(len(node.moves)):
                    n = node.N[i]
                    q = node.W[i] / n if n > 0 else 0.0
                    score = q + c_puct * node.P[i] * root_total / (1 + n)
                    if score > best_score:
                        best, best_score = i, score
            path.append((node, best))
            child = node.children[best]
            if child is None:
                child = _Node(game, game.play(node.state, node.moves[best]))
                node.children[best] = child
                value = _expand(child, evaluate, rng if rollout else None, game)
                break
            if child.terminal:
                value = child.value
                break
            node = child
        sign = -1.0  # the negamax backup
        for nd, i in reversed(path):
            nd.N[i] += 1
            nd.W[i] += sign * value
            sign = -sign
    N = np.zeros(game.n_actions)
    Q = np.zeros(game.n_actions)
    for i, a in enumerate(root.moves):
        N[a] = root.N[i]
        Q[a] = root.W[i] / root.N[i] if root.N[i] else 0.0
    return (N, Q) if return_q else N


# -- the vectorised search ------------------------------------------------------------------
class BatchMCTS:
    r"""MCTS with PUCT on preallocated node arrays, ``B`` trees searched in lockstep.

    Node ``i`` of tree ``b`` stores its state, legal moves and whether it is terminal; its
    edges store ``N``, ``W``, ``P`` ``(B, M, A)`` and the child's index (``-1``: not yet
    expanded), where ``M = n_simulations + 1`` (a simulation adds at most one node). One
    simulation of every tree: select down each tree with the vectorised :func:`puct_scores`
    (numpy over the ``B`` current nodes), expand the ``B`` new leaves with **one** call of
    ``evaluate`` (one network forward pass), back up along the ``B`` paths at once. The rules
    are those of :func:`mcts_python` (the same visit counts for the same evaluator).

    ``evaluate(states (L, 2) int64) -> (priors (L, A), values (L,))``, the values for the
    player to move at each state; priors are masked to the legal moves and renormalised.
    """

    def __init__(self, game: _games.Game, evaluate: Callable, *, c_puct: float = 1.5,
                 dirichlet_alpha: float | None = None, dirichlet_epsilon: float = 0.25):
        self.game, self.evaluate, self.c_puct = game, evaluate, float(c_puct)
        self.dirichlet_alpha, self.dirichlet_epsilon = dirichlet_alpha, dirichlet_epsilon

    def search(self, roots, n_simulations: int, rng: np.random.Generator | None = None):
        """Search every root ``(B, 2)``; return ``(N (B, A), Q (B, A))`` of the roots.

        ``rng`` draws the root's Dirichlet noise (needed iff ``dirichlet_alpha`` is set).
        """
        game, A = self.game, self.game.n_actions
        roots = np.asarray(roots, dtype=np.int64).reshape(-1, 2)
        B, M = len(roots), int(n_simulations) + 1
        done, _ = game.terminal_batch(roots)
        if done.any():
            raise ValueError(f"roots {np.flatnonzero(done).tolist()} are finished games")
        # node k of tree b is row b * M + k of every array (one integer index per lookup)
        N = np.zeros((B * M, A))
        W = np.zeros((B * M, A))
        P = np.zeros((B * M, A))
        child = np.full((B * M, A), -1, dtype=np.int64)
        states = np.zeros((B * M, 2), dtype=np.int64)
        legal = np.zeros((B * M, A), dtype=bool)
        terminal = np.zeros(B * M, dtype=bool)
        tvalue = np.zeros(B * M)
        root_rows = np.arange(B) * M
        states[root_rows] = roots
        legal[root_rows] = game.legal_batch(roots)
        prior, _ = self.evaluate(roots)
        P[root_rows] = self._normalise(prior, legal[root_rows])
        if self.dirichlet_alpha is not None:
            if rng is None:
                raise ValueError("Dirichlet noise needs rng")
            P[root_rows] = dirichlet_noise(P[root_rows], legal[root_rows],
                                           self.dirichlet_alpha, self.dirichlet_epsilon, rng)
        next_free = root_rows + 1          # the next free row of each tree
        D = game.rows * game.cols + 1      # no path is longer than the number of cells
        path_rows = np.zeros((B, D), dtype=np.int64)
        path_move = np.zeros((B, D), dtype=np.int64)
        levels = np.arange(D)
        all_b = np.arange(B)
        c = self.c_puct
        for _ in range(int(n_simulations)):
            cur = root_rows.copy()
            depth = np.zeros(B, dtype=np.int64)
            leaf = np.zeros(B, dtype=np.int64)
            is_new = np.zeros(B, dtype=bool)
            ia = all_b
            while len(ia):
                rows = cur[ia]
                n, w, p = N[rows], W[rows], P[rows]
                total = n.sum(axis=1, keepdims=True)
                q = w / np.maximum(n, 1.0)           # W = 0 where N = 0: Q = 0 there
                score = q + c * p * np.sqrt(total) / (1.0 + n)
                # a node never visited follows its prior (the rule of select_action)
                score = np.where(total == 0, p, score)
                score[~legal[rows]] = -np.inf
                a = score.argmax(axis=1)
                d = depth[ia]
                path_rows[ia, d] = rows
                path_move[ia, d] = a
                depth[ia] = d + 1
                nxt = child[rows, a]
                new = nxt < 0
                if new.any():  # expand: a new node in every tree that reached one
                    nb, fresh = ia[new], next_free[ia[new]]
                    states[fresh] = game.play_batch(states[rows[new]], a[new])
                    child[rows[new], a[new]] = fresh
                    next_free[nb] += 1
                    leaf[nb], is_new[nb] = fresh, True
                old_b, old_r = ia[~new], nxt[~new]
                stop = terminal[old_r]
                leaf[old_b[stop]] = old_r[stop]
                cur[old_b[~stop]] = old_r[~stop]
                ia = old_b[~stop]
            # evaluate the new leaves with one call
            value = tvalue[leaf]
            nb = np.flatnonzero(is_new)
            if len(nb):
                lr = leaf[nb]
                dn, tv = game.terminal_batch(states[lr])
                terminal[lr], tvalue[lr], value[nb] = dn, tv, tv
                go = nb[~dn]
                if len(go):
                    gr = leaf[go]
                    lg = game.legal_batch(states[gr])
                    legal[gr] = lg
                    prior, v = self.evaluate(states[gr])
                    P[gr] = self._normalise(prior, lg)
                    value[go] = v
            # back up: the edge at level k gets (-1)^(depth - k) v (its mover's point of view)
            bb, kk = np.nonzero(levels[None, :] < depth[:, None])
            sign = 1.0 - 2.0 * ((depth[bb] - kk) % 2)
            er, em = path_rows[bb, kk], path_move[bb, kk]
            N[er, em] += 1.0
            W[er, em] += sign * value[bb]
        Nr, Wr = N[root_rows], W[root_rows]
        return Nr, Wr / np.maximum(Nr, 1.0)

    @staticmethod
    def _normalise(prior, legal):
        p = np.asarray(prior, dtype=float) * legal
        s = p.sum(axis=1, keepdims=True)
        # a network that puts no mass on the legal moves: uniform over them
        return np.where(s > 0, p / np.where(s > 0, s, 1.0), legal / legal.sum(1, keepdims=True))


def mcts_search(game: _games.Game, state, *, n_simulations: int, evaluate: Callable,
                c_puct: float = 1.5, rng: np.random.Generator | None = None,
                dirichlet_alpha: float | None = None, dirichlet_epsilon: float = 0.25):
    """:class:`BatchMCTS` from one state: the root's ``(N (A,), Q (A,))``."""
    mcts = BatchMCTS(game, evaluate, c_puct=c_puct, dirichlet_alpha=dirichlet_alpha,
                     dirichlet_epsilon=dirichlet_epsilon)
    N, Q = mcts.search(np.array([state], dtype=np.int64), n_simulations, rng)
    return N[0], Q[0]


# -- the network and its loss -----------------------------------------------------------------
class PolicyValueNet(nn.Module):
    r"""The policy-value network :math:`(p, v) = f_\theta(s)`: an MLP trunk (two hidden layers,
    ReLU) and two heads, the move logits ``(B, A)`` (:math:`p` = their softmax) and the value
    :math:`v \in [-1, 1]` ``(B,)`` (tanh), for the player to move.

    Input: ``game.encode_batch(states)``, ``(B, 2 * rows * cols)``. Weights drawn from
    ``generator`` (a ``torch.Generator``), uniformly in :math:`\pm 1/\sqrt{\text{fan-in}}`.
    """

    def __init__(self, n_inputs: int, n_actions: int, hidden: int = 128, *,
                 generator: torch.Generator):
        super().__init__()
        with torch.random.fork_rng(devices=[]):
            self.trunk = nn.Sequential(nn.Linear(n_inputs, hidden), nn.ReLU(),
                                       nn.Linear(hidden, hidden), nn.ReLU())
            self.policy_head = nn.Linear(hidden, n_actions)
            self.value_head = nn.Linear(hidden, 1)
        with torch.no_grad():
            for m in self.modules():
                if isinstance(m, nn.Linear):
                    bound = 1.0 / m.in_features ** 0.5
                    for p in (m.weight, m.bias):
                        p.copy_(torch.rand(p.shape, generator=generator) * 2 * bound - bound)

    def forward(self, x):
        h = self.trunk(x)
        return self.policy_head(h), torch.tanh(self.value_head(h)).squeeze(-1)


def loss_terms(logits, value, pi, z, *, params=(), c: float = 1e-4, legal=None) -> dict:
    """The three terms of :func:`alphazero_loss` (``value``, ``policy``, ``l2``) and their sum
    (``loss``), as torch scalars."""
    logits = torch.as_tensor(logits)
    value = torch.as_tensor(value)
    pi = torch.as_tensor(pi, dtype=logits.dtype)
    z = torch.as_tensor(z, dtype=value.dtype)
    if legal is not None:
        legal = torch.as_tensor(legal, dtype=torch.bool)
        log_p = torch.log_softmax(logits.masked_fill(~legal, -math.inf), dim=-1)
        log_p = log_p.masked_fill(~legal, 0.0)  # pi is 0 there; 0 * -inf would be nan
    else:
        log_p = torch.log_softmax(logits, dim=-1)
    value_loss = ((z - value) ** 2).mean()
    policy_loss = -(pi * log_p).sum(dim=-1).mean()
    l2 = sum((p ** 2).sum() for p in params) if params else torch.zeros((), dtype=value.dtype)
    return {"loss": value_loss + policy_loss + c * l2, "value": value_loss,
            "policy": policy_loss, "l2": l2}


def alphazero_loss(logits, value, pi, z, *, params=(), c: float = 1e-4, legal=None):
    r"""The AlphaZero loss as the Lecture 13 deck writes it (Silver et al., 2017, eq. 1):

    .. math:: l = (z - v)^2 - \pi^\top \log p + c \lVert \theta \rVert^2,

    averaged over the batch: ``logits`` ``(B, A)`` (``p = softmax(logits)``, restricted to the
    ``legal`` moves if given), ``value`` :math:`v` ``(B,)``, the search's visit distribution
    ``pi`` ``(B, A)`` (the target: the cross-entropy is :math:`-\sum_a \pi(a) \log p(a)`, not
    the other way round), the outcome ``z`` ``(B,)`` from the mover's point of view, and the
    network's parameters ``params`` for the L2 term (weight ``c``; AlphaZero: :math:`10^{-4}`).
    """
    return loss_terms(logits, value, pi, z, params=params, c=c, legal=legal)["loss"]


# -- self-play -------------------------------------------------------------------------------
class SelfPlayData(NamedTuple):
    """``states`` (n, 2) int64, ``pi`` (n, A) the search's visit distributions, ``z`` (n,) the
    outcome for the player to move in each state, game after game (``lengths[g]`` positions
    each, in the order played); ``outcomes`` (n_games,) for the first player."""

    states: np.ndarray
    pi: np.ndarray
    z: np.ndarray
    outcomes: np.ndarray
    lengths: np.ndarray


def self_play(game: _games.Game, evaluate: Callable, *, n_games: int, n_simulations: int,
              rng: np.random.Generator, c_puct: float = 1.5, temperature_moves: int = 2,
              dirichlet_alpha: float | None = 1.0,
              dirichlet_epsilon: float = 0.25) -> SelfPlayData:
    r"""Play ``n_games`` games of the search against itself, all at once (one
    :class:`BatchMCTS` over the unfinished games per move).

    At every move: search (with root noise), record ``(s, \pi)`` with :math:`\pi` the visit
    distribution at :math:`\tau = 1`, play a move drawn from :math:`\pi` for the first
    ``temperature_moves`` moves of the game and the most visited move (:math:`\tau \to 0`)
    after. At the end, :math:`z = \pm 1, 0` **from the point of view of the player to move in
    each recorded state**: the winner's states get +1, the loser's -1.
    """
    mcts = BatchMCTS(game, evaluate, c_puct=c_puct, dirichlet_alpha=dirichlet_alpha,
                     dirichlet_epsilon=dirichlet_epsilon)
    states = game.initial_batch(n_games)
    live = np.ones(n_games, dtype=bool)
    rec_s, rec_pi, rec_game, rec_ply = [], [], [], []
    outcomes = np.zeros(n_games)
    lengths = np.zeros(n_games, dtype=np.int64)
    ply = 0
    while live.any():
        idx = np.flatnonzero(live)
        N, _ = mcts.search(states[idx], n_simulations, rng)
        pi = visit_policy(N, 1.0)
        if ply < temperature_moves:
            cum = np.cumsum(pi, axis=1)
            u = rng.random((len(idx), 1))
            a = np.minimum((cum < u * cum[:, -1:]).sum(axis=1), game.n_actions - 1)
        else:
            greedy = visit_policy(N, 0.0)
            cum = np.cumsum(greedy, axis=1)
            u = rng.random((len(idx), 1))
            a = np.minimum((cum < u * cum[:, -1:]).sum(axis=1), game.n_actions - 1)
        rec_s.append(states[idx].copy())
        rec_pi.append(pi)
        rec_game.append(idx)
        rec_ply.append(np.full(len(idx), ply))
        states[idx] = game.play_batch(states[idx], a)
        ply += 1
        done, v = game.terminal_batch(states[idx])
        fin = idx[done]
        # v is for the player to move now, who did not make the last move; the mover of ply
        # `ply - 1` gets -v; the first player moved at the even plies
        last_mover_first = (ply - 1) % 2 == 0
        outcomes[fin] = -v[done] if last_mover_first else v[done]
        lengths[fin] = ply
        live[fin] = False
    S = np.concatenate(rec_s)
    PI = np.concatenate(rec_pi)
    G = np.concatenate(rec_game)
    K = np.concatenate(rec_ply)
    z = np.where(K % 2 == 0, outcomes[G], -outcomes[G])
    order = np.lexsort((K, G))  # game by game, move by move
    return SelfPlayData(S[order], PI[order], z[order], outcomes, lengths)


# -- training --------------------------------------------------------------------------------
#: one row per training iteration
HISTORY_DTYPE = np.dtype([("iteration", np.int64), ("games", np.int64),
                          ("positions", np.int64), ("loss", np.float64),
                          ("value_loss", np.float64), ("policy_loss", np.float64),
                          ("first_player_score", np.float64), ("seconds", np.float64)])


class Trained(NamedTuple):
    """What :func:`train` returns.

    ``net``: the trained :class:`PolicyValueNet`; ``game``; ``history``: structured ndarray,
    one row per iteration (:data:`HISTORY_DTYPE`: games and positions so far, the mean loss
    and its value and policy terms over the iteration's gradient steps, the first player's mean
    score in the iteration's self-play games, seconds so far); ``info``: the settings and the
    totals.
    """

    net: PolicyValueNet
    game: Any
    history: np.ndarray
    info: dict

    def _state(self, obs):
        if isinstance(obs, tuple):
            return obs
        board = np.asarray(obs)  # a canonical board (GameEnv's observation)
        bits = self.game._cell_bits.reshape(self.game.rows, self.game.cols)
        mine = int(sum(1 << int(b) for b in bits[board == 1]))
        theirs = int(sum(1 << int(b) for b in bits[board == -1]))
        return (mine, theirs)

    def policy(self, obs) -> np.ndarray:
        """The network's move probabilities ``(A,)`` over the legal moves."""
        state = self._state(obs)
        p, _ = network_evaluator(self.net, self.game)(np.array([state], dtype=np.int64))
        p = p[0] * self.game.legal_mask(state)
        return p / p.sum()

    def value(self, obs) -> float:
        state = self._state(obs)
        return float(network_evaluator(self.net, self.game)(
            np.array([state], dtype=np.int64))[1][0])

    def act(self, obs) -> int:
        """The network's policy alone, no search: the legal move of highest prior (lowest
        index among ties). ``obs``: a state ``(mine, theirs)`` or a canonical board."""
        return int(np.argmax(self.policy(obs)))

    def search_move(self, obs, n_simulations: int = 100, c_puct: float | None = None) -> int:
        """The most visited move of a search guided by the network (no noise)."""
        state = self._state(obs)
        N, _ = mcts_search(self.game, state, n_simulations=n_simulations,
                           evaluate=network_evaluator(self.net, self.game),
                           c_puct=self.info["c_puct"] if c_puct is None else c_puct)
        return _most_visited(self.game, state, N)


def train(game, *, rng: np.random.Generator, n_iterations: int = 30,
          games_per_iteration: int = 64, n_simulations: int = 50, c_puct: float = 1.5,
          temperature_moves: int | None = None, dirichlet_alpha: float = 1.0,
          dirichlet_epsilon: float = 0.25, hidden: int = 128, lr: float = 2e-3,
          c: float = 1e-4, batch_size: int = 256, steps_per_iteration: int | None = None,
          buffer_size: int = 20000, augment: bool = True, time_budget: float | None = None,
          cpu_budget: float | None = None, net: PolicyValueNet | None = None,
          threads: int | None = 1,
          progress: bool = False) -> Trained:
    r"""AlphaZero: alternate self-play and optimisation.

    Each iteration plays ``games_per_iteration`` games of :func:`self_play` (``n_simulations``
    per move, guided by the current network), adds their :math:`(s, \pi, z)` triples (and
    their symmetric copies when ``augment``) to a FIFO buffer of ``buffer_size`` positions, then
    takes ``steps_per_iteration`` Adam steps (default: two passes over the new positions,
    symmetric copies included) on
    minibatches of ``batch_size`` drawn uniformly from the buffer, minimising
    :func:`alphazero_loss` with weight ``c`` on :math:`\lVert\theta\rVert^2`. Stops after
    ``n_iterations`` or once ``time_budget`` seconds (wall clock) or ``cpu_budget`` seconds of
    this process's CPU time have passed.

    ``game``: a :class:`~rl101.envs.games.Game` or its name. Randomness from ``rng`` only (the
    network's weights from a ``torch.Generator`` seeded from it). ``threads``: torch's threads
    while training (restored after; ``None``: unchanged). Returns :class:`Trained`.
    """
    from rl101 import _checks
    from rl101.dqn import torch_threads

    _checks.check_rng(rng, "train")
    for name in ("n_iterations", "games_per_iteration", "n_simulations", "hidden",
                 "batch_size", "buffer_size"):
        _checks.check_positive_int(locals()[name], name, "train")
    if steps_per_iteration is not None:
        _checks.check_positive_int(steps_per_iteration, "steps_per_iteration", "train")
    if temperature_moves is not None:
        _check_count(temperature_moves, "temperature_moves", zero=True)
    _checks.check_positive(lr, "lr", "train")
    _checks.check_positive(c_puct, "c_puct", "train")
    if _checks.check_number(c, "c", "train") < 0:
        raise ValueError(f"train: the L2 weight c must be >= 0; got {c}")
    _checks.check_positive(dirichlet_alpha, "dirichlet_alpha", "train")
    _checks.check_unit(dirichlet_epsilon, "dirichlet_epsilon", "train")

    with torch_threads(threads):
        return _train(**{k: v for k, v in locals().items()
                         if k not in ("torch_threads", "threads", "_checks", "name")})


def _train(game, *, rng, n_iterations, games_per_iteration, n_simulations, c_puct,
           temperature_moves, dirichlet_alpha, dirichlet_epsilon, hidden, lr, c, batch_size,
           steps_per_iteration, buffer_size, augment, time_budget, cpu_budget, net, progress):
    from tqdm.auto import tqdm

    game = _games.make_game(game)
    A = game.n_actions
    if temperature_moves is None:
        temperature_moves = 9 if A == 9 else 10  # tic-tac-toe: the whole game at tau = 1
    gen = torch.Generator().manual_seed(int(rng.integers(2**63)))
    if net is None:
        net = PolicyValueNet(2 * game.rows * game.cols, A, hidden, generator=gen)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    evaluate = network_evaluator(net, game)
    buf_x = np.zeros((buffer_size, 2 * game.rows * game.cols), dtype=np.float32)
    buf_pi = np.zeros((buffer_size, A), dtype=np.float32)
    buf_z = np.zeros(buffer_size, dtype=np.float32)
    buf_legal = np.zeros((buffer_size, A), dtype=bool)
    size = pos = 0
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    n_games = n_positions = 0
    bar = tqdm(total=n_iterations, disable=not progress, desc="alphazero")
    for it in range(n_iterations):
        net.eval()
        data = self_play(game, evaluate, n_games=games_per_iteration,
                         n_simulations=n_simulations, rng=rng, c_puct=c_puct,
                         temperature_moves=temperature_moves, dirichlet_alpha=dirichlet_alpha,
                         dirichlet_epsilon=dirichlet_epsilon)
        n_games += games_per_iteration
        n_positions += len(data.z)
        xs, pis, zs = [data.states], [data.pi], [data.z]
        if augment:
            xs, pis, zs = [], [], []
            for s, p, z in zip(data.states, data.pi, data.z):
                for s2, p2 in game.symmetries((int(s[0]), int(s[1])), p)[1:]:
                    xs.append(np.array([s2]))
                    pis.append(p2[None])
                    zs.append(np.array([z]))
            xs, pis, zs = [data.states] + xs, [data.pi] + pis, [data.z] + zs
        S, PI, Z = np.concatenate(xs), np.concatenate(pis), np.concatenate(zs)
        X, L = game.encode_batch(S), game.legal_batch(S)
        n_new = len(Z)
        idx = (pos + np.arange(n_new)) % buffer_size
        buf_x[idx], buf_pi[idx], buf_z[idx], buf_legal[idx] = X, PI, Z, L
        pos = (pos + n_new) % buffer_size
        size = min(size + n_new, buffer_size)
        net.train()
        steps = steps_per_iteration or max(1, 2 * n_new // batch_size)
        sums = np.zeros(3)
        for _ in range(steps):
            b = rng.integers(size, size=batch_size)
            logits, v = net(torch.as_tensor(buf_x[b]))
            terms = loss_terms(logits, v, torch.as_tensor(buf_pi[b]), torch.as_tensor(buf_z[b]),
                               params=list(net.parameters()), c=c,
                               legal=torch.as_tensor(buf_legal[b]))
            opt.zero_grad()
            terms["loss"].backward()
            opt.step()
            sums += [terms["loss"].item(), terms["value"].item(), terms["policy"].item()]
        net.eval()
        sums /= steps
        rows.append((it, n_games, n_positions, sums[0], sums[1], sums[2],
                     float(data.outcomes.mean()), time.perf_counter() - t0))
        bar.update(1)
        if time_budget is not None and time.perf_counter() - t0 > time_budget:
            break
        if cpu_budget is not None and time.process_time() - c0 > cpu_budget:
            break
    bar.close()
    info = {"c_puct": c_puct, "n_simulations": n_simulations, "games": n_games,
            "positions": n_positions, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0, "iterations": len(rows),
            "temperature_moves": temperature_moves}
    return Trained(net, game, np.array(rows, dtype=HISTORY_DTYPE), info)


# -- players and evaluation --------------------------------------------------------------------
def policy_player(trained: Trained) -> Callable:
    """A player (``player(game, state, rng) -> move``) that plays the network's policy alone:
    deterministic, the legal move of highest prior."""
    return lambda game, state, rng: trained.act(state)


def _most_visited(game: _games.Game, state, N) -> int:
    """The legal move with the most visits (lowest index among ties): never an occupied
    cell, even where no legal move was visited."""
    legal = np.asarray(game.legal_mask(state), dtype=bool)
    return int(np.argmax(np.where(legal, N, -1.0)))


def mcts_player(evaluate: Callable | Trained, n_simulations: int,
                c_puct: float = 1.5) -> Callable:
    """A player that plays the most visited legal move of a :class:`BatchMCTS` search (no
    noise; deterministic for a deterministic evaluator). ``evaluate``: an evaluator or a
    :class:`Trained` (its network). With ``n_simulations = 0`` the search is the prior
    alone: its legal move of highest prior."""
    if isinstance(evaluate, Trained):
        evaluate = network_evaluator(evaluate.net, evaluate.game)
    n_simulations = _check_count(n_simulations, "n_simulations", zero=True)

    def player(game, state, rng):
        if n_simulations == 0:
            p, _ = evaluate(np.array([state], dtype=np.int64))
            return _most_visited(game, state, np.asarray(p[0], dtype=float))
        N, _ = mcts_search(game, state, n_simulations=n_simulations, evaluate=evaluate,
                           c_puct=c_puct)
        return _most_visited(game, state, N)

    return player


def _check_count(n, name: str, *, zero: bool = False) -> int:
    """An integer (TypeError) at least 1, or at least 0 when ``zero`` (ValueError)."""
    from rl101 import _checks

    if not _checks.is_int(n):
        raise TypeError(f"{name} must be an integer; got {n!r}")
    if n < (0 if zero else 1):
        raise ValueError(f"{name} must be {'>= 0' if zero else 'a positive integer'}; got {n!r}")
    return int(n)


def versus_perfect(player: Callable, game: _games.Game | None = None,
                   rng: np.random.Generator | None = None) -> dict[str, tuple[int, int, int]]:
    """A deterministic tic-tac-toe ``player`` against the perfect player over **all** of its
    tie-breaks: the game tree in which the perfect player tries every optimal move.

    Returns ``{"first": (wins, draws, losses), "second": (...)}``: counts over the leaves of
    that tree, with ``player`` moving first, then second. Zero losses on both sides is perfect
    play against every perfect opponent.
    """
    game = _games.TicTacToe() if game is None else game
    rng = np.random.default_rng(0) if rng is None else rng
    out = {}
    moves: dict = {}  # the player is deterministic: one call per position

    def move(state):
        if state not in moves:
            moves[state] = player(game, state, rng)
        return moves[state]

    for side in ("first", "second"):
        counts = [0, 0, 0]

        def walk(state, players_turn):
            v = game.terminal_value(state)
            if v is not None:
                mine = v if players_turn else -v  # v for the player to move
                counts[0 if mine > 0 else (1 if mine == 0 else 2)] += 1
                return
            if players_turn:
                walk(game.play(state, move(state)), False)
            else:
                for a in _games.perfect_moves(game, state):
                    walk(game.play(state, a), True)

        walk(game.initial(), side == "first")
        out[side] = tuple(counts)
    return out


def match(game: _games.Game, player: Callable, opponent: Callable, *, n_games: int,
          rng: np.random.Generator) -> tuple[int, int, int]:
    """``(wins, draws, losses)`` of ``player`` over ``n_games`` games, moving first in the
    even-numbered ones."""
    w = d = lo = 0
    for i in range(n_games):
        if i % 2 == 0:
            r = _games.play_match(game, player, opponent, rng)
        else:
            r = -_games.play_match(game, opponent, player, rng)
        w, d, lo = w + (r > 0), d + (r == 0), lo + (r < 0)
    return int(w), int(d), int(lo)


def arena(game: _games.Game, evaluate: Callable, opponent: Callable, *, n_games: int,
          n_simulations: int, rng: np.random.Generator,
          c_puct: float = 1.5) -> tuple[int, int, int]:
    """``(wins, draws, losses)`` over ``n_games`` games against ``opponent`` (a player), moving
    first in the even-numbered ones, all games played at once: our moves come from one
    :class:`BatchMCTS` search over every game where it is our turn (no noise; the most visited
    move), or with ``n_simulations = 0`` from the prior alone (the network's policy)."""
    states = game.initial_batch(n_games)
    ours_first = np.arange(n_games) % 2 == 0
    live = np.ones(n_games, dtype=bool)
    result = np.zeros(n_games)
    mcts = BatchMCTS(game, evaluate, c_puct=c_puct)
    ply = 0
    while live.any():
        ours = live & (ours_first == (ply % 2 == 0))
        idx = np.flatnonzero(ours)
        if len(idx):
            legal = game.legal_batch(states[idx])
            if n_simulations > 0:
                N, _ = mcts.search(states[idx], n_simulations)
                a = np.argmax(np.where(legal, N, -1), axis=1)
            else:
                p, _ = evaluate(states[idx])
                a = np.argmax(np.where(legal, p, -1), axis=1)
            states[idx] = game.play_batch(states[idx], a)
        for i in np.flatnonzero(live & ~ours):
            s = (int(states[i, 0]), int(states[i, 1]))
            states[i] = game.play(s, opponent(game, s, rng))
        ply += 1
        done, v = game.terminal_batch(states)
        fin = np.flatnonzero(live & done)
        # v is for the player to move, who did not make the last move
        last_ours = ours_first[fin] == ((ply - 1) % 2 == 0)
        result[fin] = np.where(last_ours, -v[fin], v[fin])
        live[fin] = False
    return int((result > 0).sum()), int((result == 0).sum()), int((result < 0).sum())
