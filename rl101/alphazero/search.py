r"""Monte Carlo tree search with PUCT: the rules (scores, selection, backup, visit policy,
root noise), the evaluators, the plain search and the vectorised one; part of
:mod:`rl101.alphazero`.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from rl101.alphazero.network import PolicyValueNet
from rl101.envs import games as _games


# -- the search's rules ----------------------------------------------------------------------
def puct(q, n, p, sqrt_total, c_puct: float):
    r"""The PUCT formula of one move, :math:`Q + c_\text{puct}\, P \sqrt{\sum_b N_b} /
    (1 + N)`, elementwise (floats or arrays alike): the one place it is written, so that
    :func:`puct_scores`, :func:`mcts_python`'s plain loop and :class:`BatchMCTS`'s vectorised
    one compute the same number (``sqrt_total`` :math:`= \sqrt{\sum_b N(s, b)}`)."""
    return q + c_puct * p * sqrt_total / (1.0 + n)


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
    scores = puct(Q, N, P, np.sqrt(total), c_puct)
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
                    score = puct(q, n, node.P[i], root_total, c_puct)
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
                score = puct(q, n, p, np.sqrt(total), c)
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
