r"""Players built from a trained network or a search, and the matches that judge them
(against the perfect tic-tac-toe player, between two players); part of
:mod:`rl101.alphazero`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from rl101._deep import Trained
from rl101.alphazero.network import _check_count
from rl101.alphazero.search import BatchMCTS, mcts_search, network_evaluator
from rl101.envs import games as _games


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
        if evaluate.kind != "game":
            raise ValueError(f"mcts_player needs what alphazero.train returns; got a learner "
                             f"of kind {evaluate.kind!r}")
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

        def walk(state, players_turn, counts=counts):
            v = game.terminal_value(state)
            if v is not None:
                mine = v if players_turn else -v  # v for the player to move
                counts[0 if mine > 0 else (1 if mine == 0 else 2)] += 1
                return
            if players_turn:
                walk(game.play(state, move(state)), False, counts)
            else:
                for a in _games.perfect_moves(game, state):
                    walk(game.play(state, a), True, counts)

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
