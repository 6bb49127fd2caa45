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

# Layout: a package (the flat module had grown past 900 lines): network.py (the
# policy-value network, its loss), search.py (PUCT, the evaluators, MCTS plain and
# vectorised), training.py (self-play, train), players.py (players, matches). Every public
# name is re-exported here: ``from rl101 import alphazero; alphazero.train(...)``.
from rl101._deep import Trained  # noqa: F401
from rl101.alphazero.network import (  # noqa: F401
    PolicyValueNet,
    alphazero_loss,
    loss_terms,
)
from rl101.alphazero.players import (  # noqa: F401
    _most_visited,
    arena,
    match,
    mcts_player,
    policy_player,
    versus_perfect,
)
from rl101.alphazero.search import (  # noqa: F401
    BatchMCTS,
    backup,
    dirichlet_noise,
    mcts_python,
    mcts_search,
    network_evaluator,
    puct,
    puct_scores,
    rollout_evaluator,
    select_action,
    uniform_evaluator,
    visit_policy,
)
from rl101.alphazero.training import (  # noqa: F401
    HISTORY_DTYPE,
    self_play,
    train,
)

__all__ = [
    "BatchMCTS",
    "HISTORY_DTYPE",
    "PolicyValueNet",
    "Trained",
    "alphazero_loss",
    "arena",
    "backup",
    "dirichlet_noise",
    "loss_terms",
    "match",
    "mcts_player",
    "mcts_python",
    "mcts_search",
    "network_evaluator",
    "policy_player",
    "puct",
    "puct_scores",
    "rollout_evaluator",
    "select_action",
    "self_play",
    "train",
    "uniform_evaluator",
    "versus_perfect",
    "visit_policy",
]
