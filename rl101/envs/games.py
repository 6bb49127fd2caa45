r"""Two-player board games for chapter 11: tic-tac-toe and Connect-4, their exact solvers and
their graded opponents.

The interface is small and the same for both games (alpha-zero-general's ``Game`` class is the
model, made pure):

* a **state** is a pair of bitboards ``(mine, theirs)``: the stones of the player **to move**
  and of the opponent, as Python ints. The state is therefore always in **canonical form**
  (the mover's point of view), which is what negamax and AlphaZero's network want; whose turn
  it is in absolute terms follows from the number of stones (:meth:`Game.to_move`);
* ``game.legal_moves(state)`` (a list of ints) and ``game.legal_mask(state)`` (bool ``(A,)``);
* ``game.play(state, a)`` -> the next state, seen from the **next** mover (the pair swaps);
* ``game.terminal_value(state)`` -> ``None`` while the game goes on, else the outcome **from the
  point of view of the player to move**: ``-1.0`` (the previous mover has just completed a
  line) or ``0.0`` (a draw). Nobody can be to move in a won position, so ``+1`` never occurs;
* ``game.encode(state)`` -> float32 planes ``(2, rows, cols)`` (mine, theirs) for a network;
  ``game.canonical(state)`` -> the board ``(rows, cols)`` with ``+1`` for the mover's stones;
  ``game.board(state)`` -> the absolute board (``+1`` first player, ``-1`` second);
* ``game.symmetries(state, pi)`` -> the equivalent ``(state, pi)`` pairs (8 for tic-tac-toe, the
  dihedral group of the square; 2 for Connect-4, the mirror);
* batched versions on ``(B, 2)`` int64 arrays (``play_batch``, ``legal_batch``,
  ``terminal_batch``, ``encode_batch``) for the vectorised search of :mod:`rl101.alphazero`.

Exact opponents: :func:`solve_tictactoe` (memoised negamax over the 5,478 positions reachable
from the empty board), :func:`perfect_moves` / :func:`perfect_move`; for Connect-4,
:func:`solve_connect4` (negamax alpha-beta with a transposition table, exact on late positions)
and :func:`minimax_move` (depth-limited minimax, the graded opponents). Players are callables
``player(game, state, rng) -> move``: :class:`RandomPlayer`, :class:`PerfectPlayer`,
:class:`MinimaxPlayer`.

:class:`GameEnv` is a Gymnasium env playing one game against a fixed opponent, registered as
``rl101/TicTacToe-v0`` and ``rl101/ConnectFour-v0``.

References: Sutton & Barto (2018), section 1.5 (tic-tac-toe) and 16.1 (TD-Gammon);
J. Pons, *Solving Connect 4* (bitboards, http://blog.gamesolver.org); Silver et al. (2018).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import gymnasium
import numpy as np
from gymnasium import spaces

__all__ = [
    "Game", "TicTacToe", "ConnectFour", "make_game", "solve_tictactoe", "perfect_moves",
    "perfect_move", "solve_connect4", "connect4_move_values", "minimax_values", "minimax_move",
    "RandomPlayer", "PerfectPlayer", "MinimaxPlayer", "play_match", "random_positions",
    "GameEnv", "GAME_ENV_IDS",
]

State = tuple  # (mine, theirs): two bitboards, the player to move first


def _popcount(x: int) -> int:
    return bin(x).count("1")


class Game:
    """A two-player, zero-sum, alternating-move board game on bitboards (see the module doc).

    Subclasses set ``name``, ``rows``, ``cols``, ``n_actions`` and implement the bit layout
    (:meth:`_cell_bit`), :meth:`_won`, :meth:`legal_mask` and :meth:`play` (and their batched
    versions).
    """

    name = "game"
    rows = cols = n_actions = 0

    # -- the scalar interface ------------------------------------------------------------------
    def initial(self) -> State:
        """The empty board, first player to move."""
        return (0, 0)

    def legal_moves(self, state: State) -> list[int]:
        """The legal moves (ints in ``range(n_actions)``), in increasing order."""
        return [a for a in range(self.n_actions) if self._legal(state, a)]

    def legal_mask(self, state: State) -> np.ndarray:
        """Bool ``(n_actions,)``: which moves are legal (all ``False`` once the game is over)."""
        if self.terminal_value(state) is not None:
            return np.zeros(self.n_actions, dtype=bool)
        return np.array([self._legal(state, a) for a in range(self.n_actions)], dtype=bool)

    def play(self, state: State, action: int) -> State:
        """The state after the mover plays ``action``, from the next mover's point of view."""
        action = int(action)
        if not 0 <= action < self.n_actions or not self._legal(state, action):
            raise ValueError(f"{self.name}: move {action} is not legal here (legal moves "
                             f"{self.legal_moves(state)})")
        mine, theirs = state
        return (theirs, mine | self._new_stone(state, action))

    def terminal_value(self, state: State) -> float | None:
        """``None`` while the game goes on; else the outcome for the player to move: ``-1.0``
        if the previous mover has a line, ``0.0`` for a full board (a draw)."""
        mine, theirs = state
        if self._won(theirs):
            return -1.0
        if (mine | theirs) == self._full:
            return 0.0
        return None

    def is_terminal(self, state: State) -> bool:
        return self.terminal_value(state) is not None

    def to_move(self, state: State) -> int:
        """0 if the first player (X, or yellow) is to move, 1 otherwise."""
        return (_popcount(state[0]) + _popcount(state[1])) % 2

    def n_stones(self, state: State) -> int:
        return _popcount(state[0] | state[1])

    def canonical(self, state: State) -> np.ndarray:
        """The board ``(rows, cols)`` int8 from the mover's view: +1 mine, -1 theirs, 0 empty."""
        return (self._plane(state[0]) - self._plane(state[1])).astype(np.int8)

    def board(self, state: State) -> np.ndarray:
        """The absolute board ``(rows, cols)`` int8: +1 first player, -1 second player."""
        sign = 1 if self.to_move(state) == 0 else -1
        return (sign * self.canonical(state)).astype(np.int8)

    def from_board(self, board) -> State:
        """The state of an absolute board (+1 first player, -1 second, 0 empty)."""
        board = np.asarray(board)
        if board.shape != (self.rows, self.cols):
            raise ValueError(f"{self.name}: a board has shape {(self.rows, self.cols)}, "
                             f"got {board.shape}")
        first = second = 0
        for r in range(self.rows):
            for c in range(self.cols):
                if board[r, c] == 1:
                    first |= 1 << self._cell_bit(r, c)
                elif board[r, c] == -1:
                    second |= 1 << self._cell_bit(r, c)
        n1, n2 = _popcount(first), _popcount(second)
        if n1 not in (n2, n2 + 1):
            raise ValueError(f"{self.name}: {n1} stones of the first player and {n2} of the "
                             "second is no position of a game")
        return (first, second) if n1 == n2 else (second, first)

    def encode(self, state: State) -> np.ndarray:
        """Float32 ``(2, rows, cols)``: plane 0 the mover's stones, plane 1 the opponent's."""
        return np.stack([self._plane(state[0]), self._plane(state[1])]).astype(np.float32)

    def render(self, state: State) -> str:
        """Text board, first player ``X``, second ``O``, top row first."""
        chars = {1: "X", -1: "O", 0: "."}
        b = self.board(state)
        return "\n".join(" ".join(chars[int(v)] for v in row) for row in b)

    def symmetries(self, state: State, pi=None) -> list[tuple[State, np.ndarray | None]]:
        """Every ``(state', pi')`` equivalent to ``(state, pi)`` under the board's symmetries,
        the identity first; ``pi`` is a vector over the moves (or ``None``)."""
        out = []
        for bits, perm in zip(self._sym_tables(), self._sym_perms()):
            s2 = (self._apply(bits, state[0]), self._apply(bits, state[1]))
            p2 = None if pi is None else np.asarray(pi)[perm]
            out.append((s2, p2))
        return out

    # -- the batched interface -----------------------------------------------------------------
    def initial_batch(self, n: int) -> np.ndarray:
        return np.zeros((n, 2), dtype=np.int64)

    def encode_batch(self, states: np.ndarray) -> np.ndarray:
        """Float32 ``(B, 2 * rows * cols)``: the flattened :meth:`encode` of every state."""
        states = np.asarray(states, dtype=np.int64)
        bits = (states[:, :, None] >> self._cell_bits[None, None, :]) & 1
        return bits.reshape(len(states), -1).astype(np.float32)

    def terminal_batch(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(done (B,) bool, value (B,) float)``, value for the player to move (see
        :meth:`terminal_value`; 0 where not done)."""
        states = np.asarray(states, dtype=np.int64)
        lost = self._won_batch(states[:, 1])
        full = (states[:, 0] | states[:, 1]) == self._full
        return lost | full, np.where(lost, -1.0, 0.0)

    def play_batch(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """:meth:`play` for every row (no legality check: pass legal moves)."""
        states = np.asarray(states, dtype=np.int64)
        new = self._new_stone_batch(states, np.asarray(actions, dtype=np.int64))
        return np.stack([states[:, 1], states[:, 0] | new], axis=1)

    # -- helpers -------------------------------------------------------------------------------
    def _plane(self, bits: int) -> np.ndarray:
        return ((bits >> self._cell_bits) & 1).reshape(self.rows, self.cols).astype(np.float32)

    @staticmethod
    def _apply(table, bits: int) -> int:
        out = 0
        for src, dst in table:
            if bits >> src & 1:
                out |= 1 << dst
        return out

    def __repr__(self):
        return f"{type(self).__name__}()"

    def __eq__(self, other):
        return type(self) is type(other)

    def __hash__(self):
        return hash(type(self).__name__)


class TicTacToe(Game):
    """Tic-tac-toe on a 3x3 board; move ``a = 3 * row + col`` (row 0 at the top), bit ``a``.

    Three in a row (row, column or diagonal) wins; a full board without a line is a draw.
    """

    name = "tictactoe"
    rows = cols = 3
    n_actions = 9
    _full = (1 << 9) - 1
    LINES = tuple(sum(1 << c for c in line) for line in (
        (0, 1, 2), (3, 4, 5), (6, 7, 8), (0, 3, 6), (1, 4, 7), (2, 5, 8), (0, 4, 8), (2, 4, 6)))
    _cell_bits = np.arange(9, dtype=np.int64)
    _lines = np.array(LINES, dtype=np.int64)

    def _cell_bit(self, r, c):
        return 3 * r + c

    def _legal(self, state, a):
        return not ((state[0] | state[1]) >> a) & 1

    def _new_stone(self, state, a):
        return 1 << a

    def _won(self, bits: int) -> bool:
        return any(bits & m == m for m in self.LINES)

    def legal_batch(self, states):
        states = np.asarray(states, dtype=np.int64)
        occupied = (states[:, 0] | states[:, 1])[:, None] >> self._cell_bits[None, :] & 1
        done, _ = self.terminal_batch(states)
        return (occupied == 0) & ~done[:, None]

    def _won_batch(self, bits):
        return ((bits[:, None] & self._lines[None, :]) == self._lines[None, :]).any(axis=1)

    def _new_stone_batch(self, states, actions):
        return np.left_shift(np.int64(1), actions)

    @staticmethod
    @lru_cache(maxsize=1)
    def _sym_perms():
        # perm[i] = the cell of the original board that lands on cell i
        grid = np.arange(9).reshape(3, 3)
        perms = []
        for k in range(4):
            g = np.rot90(grid, k)
            perms += [g.ravel(), np.fliplr(g).ravel()]
        return tuple(np.array(p) for p in perms)

    def _sym_tables(self):
        return tuple(tuple((int(p[i]), i) for i in range(9)) for p in self._sym_perms())


class ConnectFour(Game):
    """Connect-4: 7 columns, 6 rows, stones fall to the lowest empty cell of the column played;
    four in a row (horizontal, vertical or diagonal) wins. Move = column ``0..6``.

    Bitboard (Pons's layout): cell (row ``r`` from the **bottom**, column ``c``) is bit
    ``7 c + r``; bit ``7 c + 6`` is a sentinel that stays empty, so that the line tests by shifts
    (1 vertical, 7 horizontal, 6 and 8 diagonal) never wrap. :meth:`board` shows row 0 (the
    bottom) last, as the board stands.
    """

    name = "connect4"
    rows, cols = 6, 7
    n_actions = 7
    _full = sum(((1 << 6) - 1) << (7 * c) for c in range(7))
    _cell_bits = np.array([7 * c + (5 - r) for r in range(6) for c in range(7)], dtype=np.int64)
    _bottom = np.array([1 << (7 * c) for c in range(7)], dtype=np.int64)
    _column = np.array([((1 << 6) - 1) << (7 * c) for c in range(7)], dtype=np.int64)
    _top = np.array([1 << (7 * c + 5) for c in range(7)], dtype=np.int64)

    def _cell_bit(self, r, c):  # r = 0 is the top row of the board as displayed
        return 7 * c + (5 - r)

    def _legal(self, state, a):
        return not ((state[0] | state[1]) >> (7 * a + 5)) & 1

    def _new_stone(self, state, a):
        mask = state[0] | state[1]
        return (mask + (1 << (7 * a))) & (((1 << 6) - 1) << (7 * a))

    @staticmethod
    def _won(bits: int) -> bool:
        for s in (1, 7, 6, 8):
            m = bits & (bits >> s)
            if m & (m >> (2 * s)):
                return True
        return False

    def legal_batch(self, states):
        states = np.asarray(states, dtype=np.int64)
        mask = states[:, 0] | states[:, 1]
        done, _ = self.terminal_batch(states)
        return ((mask[:, None] & self._top[None, :]) == 0) & ~done[:, None]

    @staticmethod
    def _won_batch(bits):
        won = np.zeros(bits.shape, dtype=bool)
        for s in (1, 7, 6, 8):
            m = bits & (bits >> s)
            won |= (m & (m >> (2 * s))) != 0
        return won

    def _new_stone_batch(self, states, actions):
        mask = states[:, 0] | states[:, 1]
        return (mask + self._bottom[actions]) & self._column[actions]

    @staticmethod
    def _sym_perms():
        return (np.arange(7), np.arange(7)[::-1].copy())

    @staticmethod
    @lru_cache(maxsize=1)
    def _sym_tables():
        ident = tuple((7 * c + r, 7 * c + r) for c in range(7) for r in range(6))
        mirror = tuple((7 * c + r, 7 * (6 - c) + r) for c in range(7) for r in range(6))
        return (ident, mirror)


def make_game(name: str | Game) -> Game:
    """``"tictactoe"`` or ``"connect4"`` (or a :class:`Game`, returned as is)."""
    if isinstance(name, Game):
        return name
    games = {"tictactoe": TicTacToe, "connect4": ConnectFour}
    if name not in games:
        raise ValueError(f"unknown game {name!r}: choose one of {sorted(games)}")
    return games[name]()


# -- tic-tac-toe: memoised negamax ------------------------------------------------------------
@lru_cache(maxsize=1)
def solve_tictactoe() -> dict[State, float]:
    r"""The value of every tic-tac-toe position reachable from the empty board, for the player
    to move, by memoised negamax:

    .. math:: V(x) = \max_a -V(\mathrm{play}(x, a)), \qquad V(x) = \text{outcome at the end.}

    Returns a dict ``state -> value`` in ``{-1, 0, 1}`` with 5,478 entries (terminal positions
    included); the empty board's value is 0 (perfect play draws).
    """
    game = TicTacToe()
    values: dict[State, float] = {}

    def negamax(state):
        if state in values:
            return values[state]
        v = game.terminal_value(state)
        if v is None:
            v = max(-negamax(game.play(state, a)) for a in game.legal_moves(state)) + 0.0
        values[state] = v
        return v

    negamax(game.initial())
    return values


def _check_ttt(game, state):
    if not isinstance(game, TicTacToe):
        raise ValueError(f"perfect play is tabulated for tic-tac-toe only, not {game!r} "
                         "(use solve_connect4 for late Connect-4 positions)")
    values = solve_tictactoe()
    if state not in values:
        raise ValueError(f"{state!r} is not a tic-tac-toe position reachable by legal play")
    if game.terminal_value(state) is not None:
        raise ValueError("the game is over: there is no move to make")
    return values


def perfect_moves(game: Game, state: State) -> list[int]:
    """Every optimal move of tic-tac-toe position ``state`` (the negamax value's argmax set)."""
    values = _check_ttt(game, state)
    moves = game.legal_moves(state)
    q = [-values[game.play(state, a)] for a in moves]
    best = max(q)
    return [a for a, v in zip(moves, q) if v == best]


def perfect_move(game: Game, state: State, rng: np.random.Generator | None = None) -> int:
    """An optimal tic-tac-toe move: the lowest-numbered one, or uniformly among the optimal
    ones when ``rng`` is given."""
    moves = perfect_moves(game, state)
    return moves[0] if rng is None else int(moves[rng.integers(len(moves))])


# -- Connect-4: alpha-beta with a transposition table ------------------------------------------
_ORDER = (3, 2, 4, 1, 5, 0, 6)  # centre columns first: more cutoffs


def solve_connect4(state: State, *, table: dict | None = None,
                   max_nodes: int = 5_000_000) -> int:
    r"""The exact game-theoretic value (``+1`` win, ``0`` draw, ``-1`` loss, for the player to
    move) of a Connect-4 position, by negamax alpha-beta with a transposition table.

    .. math:: V(x) = \max_a -V(\mathrm{play}(x, a))

    searched with the window :math:`[\alpha, \beta] \subseteq [-1, 1]`, centre columns first,
    an immediate win taken at once. The table maps a position to ``(value, flag)`` (exact, a
    lower or an upper bound). Practical for late positions (about 16 empty cells or fewer in
    pure Python); ``RuntimeError`` past ``max_nodes`` nodes. Pass the same ``table`` to several
    calls to share the work.
    """
    game = _C4
    table = {} if table is None else table
    nodes = [0]

    def negamax(s, alpha, beta):
        nodes[0] += 1
        if nodes[0] > max_nodes:
            raise RuntimeError(f"solve_connect4: more than {max_nodes} nodes (too early a "
                               "position for the exact solver)")
        mine, theirs = s
        mask = mine | theirs
        if mask == game._full:
            return 0
        moves = [c for c in _ORDER if not (mask >> (7 * c + 5)) & 1]
        for c in moves:  # an immediate win
            if game._won(mine | game._new_stone(s, c)):
                return 1
        if _popcount(mask) >= 41:  # one move left that does not win: a draw
            return 0
        alpha0 = alpha
        hit = table.get(s)
        if hit is not None:
            v, flag = hit
            if flag == 0:
                return v
            if flag > 0:
                alpha = max(alpha, v)
            else:
                beta = min(beta, v)
            if alpha >= beta:
                return v
        best = -2
        for c in moves:
            v = -negamax((theirs, mine | game._new_stone(s, c)), -beta, -alpha)
            if v > best:
                best = v
            if v > alpha:
                alpha = v
            if alpha >= beta:
                break
        flag = 0 if alpha0 < best < beta else (1 if best >= beta else -1)
        table[s] = (best, flag)
        return best

    v = game.terminal_value(state)
    if v is not None:
        return int(v)
    return negamax(state, -1, 1)


def connect4_move_values(state: State, *, table: dict | None = None,
                         max_nodes: int = 5_000_000) -> dict[int, int]:
    """The exact value of every legal move of a Connect-4 position for the player to move
    (``move -> +1 / 0 / -1``): the move is optimal iff its value is the maximum."""
    game = _C4
    table = {} if table is None else table
    out = {}
    for a in game.legal_moves(state):
        child = game.play(state, a)
        v = game.terminal_value(child)
        out[a] = int(-v) if v is not None else -solve_connect4(child, table=table,
                                                               max_nodes=max_nodes)
    return out


# -- depth-limited minimax -------------------------------------------------------------------
def minimax_values(game: Game, state: State, depth: int,
                   heuristic: Callable[[Game, State], float] | None = None) -> np.ndarray:
    r"""Depth-limited negamax values of every move for the player to move, ``(A,)`` float with
    ``-inf`` on illegal moves: :math:`q(a) = -V_{d-1}(\mathrm{play}(x, a))`, where
    :math:`V_0` is ``heuristic`` (0 if ``None``) on a non-terminal leaf and the outcome on a
    terminal one. ``depth`` counts plies, the move itself included (``depth = 1`` sees only
    immediate wins; ``depth = 2`` also the opponent's immediate replies)."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")

    def value(s, d):
        v = game.terminal_value(s)
        if v is not None:
            return v
        if d == 0:
            return 0.0 if heuristic is None else float(heuristic(game, s))
        return max(-value(game.play(s, a), d - 1) for a in game.legal_moves(s))

    q = np.full(game.n_actions, -np.inf)
    for a in game.legal_moves(state):
        q[a] = -value(game.play(state, a), depth - 1)
    return q


def minimax_move(game: Game, state: State, depth: int, rng: np.random.Generator,
                 heuristic=None) -> int:
    """A depth-limited minimax move, uniformly among the best (:func:`minimax_values`)."""
    q = minimax_values(game, state, depth, heuristic)
    best = np.flatnonzero(q == q.max())
    return int(best[rng.integers(len(best))])


class RandomPlayer:
    """Plays a uniformly random legal move."""

    def __call__(self, game, state, rng):
        moves = game.legal_moves(state)
        return int(moves[rng.integers(len(moves))])

    def __repr__(self):
        return "RandomPlayer()"


class PerfectPlayer:
    """Tic-tac-toe's perfect player: an optimal move, uniformly among the optimal ones."""

    def __call__(self, game, state, rng):
        return perfect_move(game, state, rng)

    def __repr__(self):
        return "PerfectPlayer()"


class MinimaxPlayer:
    """Depth-limited minimax (:func:`minimax_move`), random among equally good moves."""

    def __init__(self, depth: int, heuristic=None):
        self.depth, self.heuristic = depth, heuristic

    def __call__(self, game, state, rng):
        return minimax_move(game, state, self.depth, rng, self.heuristic)

    def __repr__(self):
        return f"MinimaxPlayer(depth={self.depth})"


def play_match(game: Game, first, second, rng: np.random.Generator,
               state: State | None = None) -> float:
    """Play one game between two players; the outcome for ``first`` (+1, 0, -1)."""
    state = game.initial() if state is None else state
    players = (first, second)
    turn = 0
    while True:
        v = game.terminal_value(state)
        if v is not None:
            return v if turn == 0 else -v  # v is for the player to move
        state = game.play(state, players[turn](game, state, rng))
        turn = 1 - turn


def random_positions(game: Game, n: int, rng: np.random.Generator, min_stones: int = 0,
                     max_stones: int | None = None) -> list[State]:
    """``n`` non-terminal positions reached by uniformly random play, each after a number of
    stones drawn uniformly in ``[min_stones, max_stones]`` (a game that ends first is
    discarded)."""
    out = []
    max_stones = game.rows * game.cols - 1 if max_stones is None else max_stones
    while len(out) < n:
        s = game.initial()
        target = int(rng.integers(min_stones, max_stones + 1))
        while game.n_stones(s) < target and not game.is_terminal(s):
            m = game.legal_moves(s)
            s = game.play(s, m[rng.integers(len(m))])
        if not game.is_terminal(s):
            out.append(s)
    return out


_C4 = ConnectFour()


# -- the Gymnasium env ----------------------------------------------------------------------
class GameEnv(gymnasium.Env):
    """One game of tic-tac-toe or Connect-4 against a fixed opponent.

    ## Description
    The agent plays ``agent_first`` (or second, or a random side each episode); the opponent is
    a player ``opponent(game, state, rng) -> move`` (default: uniformly random), fed the env's
    ``self.np_random``.

    ## Action Space
    ``Discrete(n_actions)``: a cell (tic-tac-toe, ``3 row + col``) or a column (Connect-4).
    ``info["action_mask"]`` tells the legal ones.

    ## Observation Space
    ``Box(-1, 1, (rows, cols), int8)``: the board from the agent's point of view (+1 its
    stones, -1 the opponent's), :meth:`Game.canonical`.

    ## Rewards
    +1 for a win, -1 for a loss, 0 for a draw and for every move before the end; an illegal
    move loses at once (reward -1, ``info["illegal"] = True``).

    ## Episode End
    Terminated when the game ends (or on an illegal move); never truncated.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, game: str | Game = "tictactoe", opponent=None,
                 agent_first: bool | None = True, render_mode: str | None = None):
        self.game = make_game(game)
        self.opponent = RandomPlayer() if opponent is None else opponent
        self.agent_first = agent_first
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(self.game.n_actions)
        self.observation_space = spaces.Box(-1, 1, (self.game.rows, self.game.cols), np.int8)
        self.state = self.game.initial()

    def _obs(self):
        return self.game.canonical(self.state)

    def _info(self, **extra):
        return {"action_mask": self.game.legal_mask(self.state).astype(np.int8), **extra}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.game.initial()
        first = self.agent_first
        if first is None:
            first = bool(self.np_random.integers(2))
        if not first:
            self.state = self.game.play(self.state,
                                        self.opponent(self.game, self.state, self.np_random))
        return self._obs(), self._info()

    def step(self, action):
        game = self.game
        if not game.legal_mask(self.state)[int(action)]:
            return self._obs(), -1.0, True, False, self._info(illegal=True)
        self.state = game.play(self.state, int(action))
        v = game.terminal_value(self.state)
        if v is not None:  # v is the opponent's outcome
            return self._obs_agent(), float(-v), True, False, self._info()
        self.state = game.play(self.state, self.opponent(game, self.state, self.np_random))
        v = game.terminal_value(self.state)
        if v is not None:
            return self._obs(), float(v), True, False, self._info()
        return self._obs(), 0.0, False, False, self._info()

    def _obs_agent(self):
        # after the agent's own (last) move the opponent is to move: flip back to the agent
        return (-self.game.canonical(self.state)).astype(np.int8)

    def render(self):
        if self.render_mode == "ansi":
            return self.game.render(self.state)
        return None


#: the ids registered on import (``gym.make("rl101/TicTacToe-v0", opponent=...)``)
GAME_ENV_IDS = {
    "rl101/TicTacToe-v0": {"entry_point": "rl101.envs.games:GameEnv",
                           "kwargs": {"game": "tictactoe"}},
    "rl101/ConnectFour-v0": {"entry_point": "rl101.envs.games:GameEnv",
                             "kwargs": {"game": "connect4"}},
}
for _env_id, _kwargs in GAME_ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, **_kwargs)
del _env_id, _kwargs
