r"""Gridworlds from a text layout, and the lecture decks' grids as presets.

A layout is a list of equal-length strings (or one multi-line string), one character a cell:

====  ==========================================================================
char  cell
====  ==========================================================================
``.`` free cell
``S`` start cell (free; the episode starts here; several ``S`` = uniform start over them)
``#`` wall: moves into it are blocked
``X`` cliff: entering it pays its reward and sends the agent back to the start
      (Sutton & Barto, example 6.6); the episode goes on
other a terminal cell, whose reward is given by the ``rewards`` legend
      (defaults: :data:`DEFAULT_REWARDS`, ``G``/``+`` goal +1, ``P``/``-`` pit -1, ``C`` cat -1,
      and the cliff ``X`` -100)
====  ==========================================================================

**States.** State ``s = row * ncol + col``, row 0 at the top, for *every* cell, walls
included (so that ``V`` reshapes to the grid). Wall cells are flagged terminal in the MDP
(absorbing, reward 0, so ``V = 0`` there and ``gamma = 1`` is allowed) and are listed in
``mdp.walls`` for display; they are never entered. Cliff cells are ordinary non-terminal
states that are never occupied (their outgoing moves are those of a free cell, as in
Gymnasium's CliffWalking).

**Actions.** One order everywhere: ``UP = 0`` (North), ``RIGHT = 1`` (East), ``DOWN = 2``
(South), ``LEFT = 3`` (West), as Gymnasium's CliffWalking and the decks' Q tables
("North East South West"). :data:`ACTIONS` ``= ("N", "E", "S", "W")``.

**Dynamics** (the decks' noisy grid): the intended move happens with probability
``1 - noise``, each of the two perpendicular moves with probability ``noise / 2``; a move
into a wall or off the grid leaves the agent where it is.

**Rewards**, on transitions. Every move from a non-terminal cell pays ``living_reward``;
a move that enters a special cell (terminal or cliff) pays the cell's legend reward

* in addition to it (``reward_mode="add"``, Russell & Norvig's :math:`R(s) = -0.04` per
  non-terminal state, which reproduces their values exactly), or
* instead of it (``reward_mode="replace"``: "+10 for reaching the goal, -1 for all other
  turns" of the topic notes, the RL 101 deck's "cat: -1000", Sutton & Barto's cliff, whose
  step into the cliff pays -100 and not -101).

References: Russell & Norvig, *Artificial Intelligence: A Modern Approach*, section 17.1
(the 4x3 world); Sutton & Barto (2018), examples 6.6 (cliff walking) and 8.1 (Dyna maze).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from io import StringIO
from types import MappingProxyType
from typing import Literal

import numpy as np

from rl101 import _checks as ck
from rl101._checks import as_policy_matrix, check_deterministic
from rl101.envs.tabular import TabularEnv
from rl101.mdp import MDP

__all__ = [
    "ACTIONS",
    "ACTION_NAMES",
    "ARROWS",
    "CLIFF",
    "DEFAULT_REWARDS",
    "DOWN",
    "EAST",
    "FREE",
    "LEFT",
    "MOVES",
    "NORTH",
    "PRESETS",
    "RIGHT",
    "SOUTH",
    "START",
    "UP",
    "WALL",
    "WEST",
    "GridMDP",
    "GridPreset",
    "GridWorldEnv",
    "grid_values_to_array",
    "gridworld",
    "policy_arrows",
]

# -- the one action order ------------------------------------------------------------------
UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
NORTH, EAST, SOUTH, WEST = UP, RIGHT, DOWN, LEFT
ACTIONS = ("N", "E", "S", "W")
ACTION_NAMES = ("North", "East", "South", "West")
ARROWS = ("↑", "→", "↓", "←")
#: ``MOVES[a] = (d_row, d_col)``; row 0 is the top row, so North is ``d_row = -1``.
MOVES = np.array([(-1, 0), (0, 1), (1, 0), (0, -1)])

# -- layout characters ---------------------------------------------------------------------
WALL, FREE, START, CLIFF = "#", ".", "S", "X"
_RESERVED = frozenset((WALL, FREE, START))
#: Legend used for any character a call does not define: terminal cells, and the cliff.
DEFAULT_REWARDS: Mapping[str, float] = MappingProxyType(
    {"G": 1.0, "+": 1.0, "P": -1.0, "-": -1.0, "C": -1.0, CLIFF: -100.0}
)

_CELL = 16  # pixels per cell of the rgb_array image
_RGB = {
    "free": (236, 236, 236),
    "start": (200, 220, 255),
    "wall": (60, 60, 60),
    "good": (90, 180, 90),
    "bad": (200, 70, 70),
    "cliff": (110, 40, 40),
    "agent": (30, 90, 220),
    "line": (255, 255, 255),
}


# -- defaults a preset may override --------------------------------------------------------
class _Default(float):
    """A default argument value that knows it is one.

    ``gridworld("maze")`` must use the maze's ``noise = 0`` while ``gridworld("maze",
    noise=0.2)`` must use 0.2: the function's defaults are instances of this class, and a
    preset's value replaces an argument only when it is still such a default. It prints as a
    plain float, so ``help(gridworld)`` reads ``noise: float = 0.2``.
    """

    __slots__ = ()


class _DefaultStr(str):
    """The same marker for string defaults."""

    __slots__ = ()


_NOISE = _Default(0.2)
_LIVING = _Default(0.0)
_GAMMA = _Default(0.9)
_MODE = _DefaultStr("add")


def _is_default(value) -> bool:
    return isinstance(value, (_Default, _DefaultStr))


@dataclass(frozen=True)
class GridPreset:
    """A named layout with its legend and the parameters its lecture deck fixes.

    ``None`` fields fall back to :func:`gridworld`'s own defaults; explicit arguments to
    :func:`gridworld` always win.
    """

    layout: tuple[str, ...]
    rewards: Mapping[str, float] = field(default_factory=dict)
    noise: float | None = None
    living_reward: float | None = None
    gamma: float | None = None
    reward_mode: str | None = None
    #: time limit of the registered environment: a safety net against a greedy policy that
    #: bumps into a wall for ever, set at 6 to 9 times the mean episode length of the uniform
    #: random policy so that it rarely cuts an exploring agent short (the cliff, where the
    #: random walk needs 6453 steps on average, gets 10000)
    max_episode_steps: int = 1000
    source: str = ""


PRESETS: Mapping[str, GridPreset] = MappingProxyType({
    # Russell & Norvig's 4x3 world; noise / discount / living reward of the Berkeley slides of
    # the Lecture 13 deck ("Noise = 0.2 Discount = 0.9 Living reward = 0"); R&N's own numbers need
    # living_reward=-0.04, gamma=1.
    "book": GridPreset(
        layout=(
            "...+",
            ".#.-",
            "S...",
        ),
        rewards={"+": 1.0, "-": -1.0},
        max_episode_steps=200,
        source="Russell & Norvig 17.1; the Lecture 13 deck (CS188 grid) and the topic notes",
    ),
    # Sutton & Barto's Dyna maze (example 8.1, 6x9) with the SCOOL deck's reward: 100 at the
    # goal, 0 otherwise; the agent starts "from any location" (no S: uniform start).
    "maze": GridPreset(
        layout=(
            ".......#G",
            "..#....#.",
            "..#....#.",
            "..#......",
            ".....#...",
            ".........",
        ),
        rewards={"G": 100.0},
        noise=0.0,
        reward_mode="replace",
        max_episode_steps=5000,
        source="the SCOOL deck (maze escape, r = 100 at the goal); Sutton & Barto example 8.1",
    ),
    # The RL 101 deck's mouse: cheese (G) +100, cat (C) -1000, step -1, deterministic moves;
    # its Q(s, a) = r + max Q(s', a) has no discount. The bottom row is the deck's walk
    # (mouse, two steps, a cat, the cheese).
    "mouse": GridPreset(
        layout=(
            ".....",
            ".....",
            "..C..",
            ".....",
            "S..CG",
        ),
        rewards={"G": 100.0, "C": -1000.0},
        noise=0.0,
        living_reward=-1.0,
        gamma=1.0,
        reward_mode="replace",
        max_episode_steps=200,
        source="the RL 101 deck (find the cheese, avoid the cat)",
    ),
    # The topic notes' Q-learning worked example: 10x10, (x, y) with y up, start (0, 0),
    # goal (6, 6) (Q((5,6), East) = 10), "+10 for reaching goal, -1 for all other turns".
    "worked": GridPreset(
        layout=(
            "..........",
            "..........",
            "..........",
            "......G...",
            "..........",
            "..........",
            "..........",
            "..........",
            "..........",
            "S.........",
        ),
        rewards={"G": 10.0},
        noise=0.0,
        living_reward=-1.0,
        gamma=1.0,
        reward_mode="replace",
        max_episode_steps=2000,
        source="topic notes, 'Worked example: Q-learning in Gridworld'",
    ),
    # Sutton & Barto example 6.6: -1 per step (the step into the goal included), -100 for
    # the step into the cliff, which sends the agent back to S.
    "cliff": GridPreset(
        layout=(
            "............",
            "............",
            "............",
            "SXXXXXXXXXXG",
        ),
        rewards={"G": -1.0, CLIFF: -100.0},
        noise=0.0,
        living_reward=-1.0,
        gamma=1.0,
        reward_mode="replace",
        max_episode_steps=10000,
        source="Sutton & Barto example 6.6; Gymnasium CliffWalking-v1",
    ),
})


# -- parsing -------------------------------------------------------------------------------
def _parse_layout(layout: str | Sequence[str]) -> list[str]:
    """A layout as a list of rows; a multi-line string has its lines stripped."""
    if isinstance(layout, str):
        rows = [line.strip() for line in layout.strip().splitlines()]
    else:
        try:
            rows = list(layout)
        except TypeError:
            raise TypeError(
                f"layout must be a preset name, a multi-line string or a list of strings; "
                f"got {type(layout).__name__}"
            ) from None
        if not all(isinstance(row, str) for row in rows):
            raise TypeError("a layout given as a list must hold strings, one per row")
    if not rows or not rows[0]:
        raise ValueError("the layout is empty")
    ncol = len(rows[0])
    for i, row in enumerate(rows):
        if len(row) != ncol:
            raise ValueError(
                f"the layout is ragged: row {i} has {len(row)} characters, row 0 has {ncol} "
                f"(every row must have the same length; use '#' for walls)"
            )
    return rows


def _resolve(layout, noise, living_reward, gamma, rewards, reward_mode):
    """Look a preset name up and apply its parameters where the caller left a default.

    Returns ``(name, layout, noise, living_reward, gamma, legend, reward_mode)``.
    """
    if rewards is not None and not isinstance(rewards, Mapping):
        raise TypeError("rewards must be a mapping from a layout character to a reward")
    legend = dict(DEFAULT_REWARDS)
    name = None
    if isinstance(layout, str) and layout in PRESETS:
        name = layout
        preset = PRESETS[name]
        layout = preset.layout
        legend.update(preset.rewards)
        if _is_default(noise) and preset.noise is not None:
            noise = preset.noise
        if _is_default(living_reward) and preset.living_reward is not None:
            living_reward = preset.living_reward
        if _is_default(gamma) and preset.gamma is not None:
            gamma = preset.gamma
        if _is_default(reward_mode) and preset.reward_mode is not None:
            reward_mode = preset.reward_mode
    elif isinstance(layout, str) and "\n" not in layout.strip():
        # one line: a preset name, unless it is made of layout characters only ("S..G")
        layout_chars = _RESERVED | set(legend) | set(rewards or ())
        if not layout.strip() or not set(layout.strip()) <= layout_chars:
            raise ValueError(
                f"unknown gridworld preset {layout!r}; the presets are {sorted(PRESETS)}, "
                "or pass a text layout (a multi-line string or a list of strings)"
            )
    if rewards is not None:
        legend.update(rewards)
    ck.check_unit(noise, "noise")
    for label, value in (("living_reward", living_reward), ("gamma", gamma)):
        ck.check_number(value, label, finite=False)
    return (name, layout, float(noise), float(living_reward), float(gamma), legend,
            str(reward_mode))


def _check_legend(legend: Mapping[str, float]) -> dict[str, float]:
    out = {}
    for ch, value in legend.items():
        if not isinstance(ch, str):
            raise TypeError(f"reward legend keys must be single characters; got {ch!r}")
        if len(ch) != 1 or ch.isspace():
            raise ValueError(f"reward legend keys must be single characters; got {ch!r}")
        if ch in _RESERVED:
            raise ValueError(
                f"{ch!r} cannot be given a reward: '#' is a wall, '.' a free cell, 'S' the start"
            )
        out[ch] = ck.check_number(value, f"the reward of {ch!r}")
    return out


# -- the MDP -------------------------------------------------------------------------------
class GridMDP(MDP):
    """A gridworld MDP: an :class:`~rl101.mdp.MDP` that also knows its grid.

    Built by :func:`gridworld`; see the module docstring for the conventions.

    Attributes
    ----------
    nrow, ncol : int
        Grid size; ``S = nrow * ncol``.
    grid : list of str
        The layout, one string per row (row 0 at the top).
    chars : ndarray of str (S,)
        The layout character of each state.
    walls, cliffs : ndarray of bool (S,)
        Wall cells (also flagged in ``terminal``) and cliff cells.
    exits : ndarray of bool (S,)
        Terminal cells that are not walls (goals, pits, ...).
    cell_rewards : dict
        The legend in use: character -> reward.
    noise, living_reward : float
    reward_mode : {"add", "replace"}
    name : str or None
        The preset name, if built from one.
    """

    def __init__(
        self,
        P,
        R,
        gamma: float,
        *,
        grid: Sequence[str],
        cell_rewards: Mapping[str, float],
        noise: float,
        living_reward: float,
        reward_mode: str,
        terminal,
        initial,
        name: str | None = None,
    ) -> None:
        self.grid = list(grid)
        self.nrow, self.ncol = len(self.grid), len(self.grid[0])
        self.chars = np.array(list("".join(self.grid)), dtype=object)  # plain str items
        states = [divmod(s, self.ncol) for s in range(self.nrow * self.ncol)]
        super().__init__(P, R, gamma, terminal=terminal, states=states, actions=list(ACTIONS),
                         initial=initial)
        self.walls = self.chars == WALL
        self.cliffs = self.chars == CLIFF
        self.exits = self.terminal & ~self.walls
        self.cell_rewards = dict(cell_rewards)
        self.noise = float(noise)
        self.living_reward = float(living_reward)
        self.reward_mode = reward_mode
        self.name = name

    def __repr__(self) -> str:
        what = f"{self.name!r}, " if self.name else ""
        return (
            f"GridMDP({what}{self.nrow}x{self.ncol}, noise={self.noise}, "
            f"living_reward={self.living_reward}, gamma={self.gamma})"
        )

    # -- coordinates ------------------------------------------------------------------------
    def cell(self, s: int) -> tuple[int, int]:
        """``(row, col)`` of state ``s`` (row 0 at the top)."""
        if not 0 <= int(s) < self.n_states:
            raise ValueError(f"state {s} is outside 0..{self.n_states - 1}")
        return divmod(int(s), self.ncol)

    def state(self, row: int, col: int) -> int:
        """State index of cell ``(row, col)``: ``row * ncol + col``."""
        if not (0 <= row < self.nrow and 0 <= col < self.ncol):
            raise ValueError(f"cell ({row}, {col}) is outside the {self.nrow}x{self.ncol} grid")
        return int(row) * self.ncol + int(col)

    def xy(self, s: int, *, base: int = 0) -> tuple[int, int]:
        """Cartesian ``(x, y)`` of state ``s``: x to the East, y to the North, origin at the
        bottom-left cell, numbered from ``base`` (Russell & Norvig's 4x3 world uses
        ``base=1``: the start is (1, 1); the worked-example grid uses ``base=0``)."""
        row, col = self.cell(s)
        return col + base, self.nrow - 1 - row + base

    def state_xy(self, x: int, y: int, *, base: int = 0) -> int:
        """State index of the cell at Cartesian ``(x, y)`` (see :meth:`xy`)."""
        return self.state(self.nrow - 1 - (y - base), x - base)

    # -- display helpers --------------------------------------------------------------------
    def as_grid(self, V, *, terminal_rewards: bool = False) -> np.ndarray:
        """Reshape a state vector ``V`` (S,) to the grid ``(nrow, ncol)``, NaN on walls.

        With ``terminal_rewards=True`` terminal cells show their reward instead of their
        value (0), as the decks print value tables (``1.0`` and ``-1.0`` in the 4x3 world).
        """
        V = np.asarray(V, dtype=float)
        if V.shape != (self.n_states,):
            raise ValueError(f"V must have shape ({self.n_states},); got {V.shape}")
        out = V.copy()
        if terminal_rewards:
            for s in np.flatnonzero(self.exits):
                out[s] = self.cell_rewards[self.chars[s]]
        out[self.walls] = np.nan
        return out.reshape(self.nrow, self.ncol)

    def policy_arrows(self, pi, *, letters: bool = False) -> list[str]:
        """One string per row with the action of ``pi`` in each cell.

        ``pi`` is a deterministic policy (S,) or a stochastic one (S, A) (its most probable
        action is shown). Arrows ``↑ → ↓ ←`` (or ``N E S W`` with ``letters=True``); walls
        and terminal cells show their layout character, cliffs ``X``::

            → → → +
            ↑ # ↑ -
            ↑ ← ← ←
        """
        S, A = self.shape
        if np.ndim(pi) == 2:
            actions = np.argmax(as_policy_matrix(pi, S, A), axis=1)
        else:
            actions = check_deterministic(pi, S, A)
        symbols = ACTIONS if letters else ARROWS
        cells = [
            self.chars[s] if (self.terminal[s] or self.cliffs[s]) else symbols[actions[s]]
            for s in range(S)
        ]
        return [" ".join(cells[r * self.ncol:(r + 1) * self.ncol]) for r in range(self.nrow)]

    # -- rendering (used by TabularEnv) -----------------------------------------------------
    def render_ansi(self, s: int | None = None, last_action: int | None = None) -> str:
        """The grid as text, the agent (in state ``s``) drawn as ``@``."""
        out = StringIO()
        for r, row in enumerate(self.grid):
            cells = list(row)
            if s is not None and s // self.ncol == r:
                cells[s % self.ncol] = "@"
            out.write(" ".join(cells) + "\n")
        if last_action is not None:
            out.write(f"  ({ACTION_NAMES[last_action]})\n")
        return out.getvalue()

    def render_rgb(self, s: int | None = None) -> np.ndarray:
        """The grid as a ``uint8`` image ``(nrow * 16, ncol * 16, 3)``.

        Free cells light grey, the start light blue, walls dark grey, cliffs dark red, the
        terminal cells with the highest reward green (the goal) and the others red (pits,
        cats); the agent (in state ``s``) is a blue square.
        """
        colours = np.empty((self.n_states, 3), dtype=np.uint8)
        colours[:] = _RGB["free"]
        colours[self.chars == START] = _RGB["start"]
        colours[self.walls] = _RGB["wall"]
        colours[self.cliffs] = _RGB["cliff"]
        exits = np.flatnonzero(self.exits)
        rewards = np.array([self.cell_rewards[self.chars[t]] for t in exits])
        # the best exits green (the goal), others red
        for t, reward in zip(exits, rewards, strict=True):
            colours[t] = _RGB["good" if reward == rewards.max() else "bad"]
        img = colours.reshape(self.nrow, self.ncol, 3)
        img = np.repeat(np.repeat(img, _CELL, axis=0), _CELL, axis=1)
        img[::_CELL, :] = _RGB["line"]  # one-pixel grid lines
        img[:, ::_CELL] = _RGB["line"]
        if s is not None:
            r, c = divmod(int(s), self.ncol)
            q = _CELL // 4
            img[r * _CELL + q:(r + 1) * _CELL - q, c * _CELL + q:(c + 1) * _CELL - q] = (
                _RGB["agent"]
            )
        return img


def grid_values_to_array(mdp: GridMDP, V, *, terminal_rewards: bool = False) -> np.ndarray:
    """``mdp.as_grid(V)``: the values of a gridworld as a ``(nrow, ncol)`` array, NaN on walls."""
    return mdp.as_grid(V, terminal_rewards=terminal_rewards)


def policy_arrows(mdp: GridMDP, pi, *, letters: bool = False) -> list[str]:
    """``mdp.policy_arrows(pi)``: a gridworld policy as rows of arrows."""
    return mdp.policy_arrows(pi, letters=letters)


# -- the factory ---------------------------------------------------------------------------
def gridworld(
    layout: str | Sequence[str] = "book",
    *,
    noise: float = _NOISE,
    living_reward: float = _LIVING,
    gamma: float = _GAMMA,
    rewards: Mapping[str, float] | None = None,
    reward_mode: Literal["add", "replace"] = _MODE,
) -> GridMDP:
    r"""A gridworld MDP from a preset name or a text layout.

    Parameters
    ----------
    layout : str or sequence of str
        A preset name (:data:`PRESETS`: ``"book"``, ``"maze"``, ``"mouse"``, ``"worked"``,
        ``"cliff"``), a multi-line string, or a list of equal-length strings; characters as in
        the module docstring (``#`` wall, ``.`` free, ``S`` start, ``X`` cliff, legend
        characters terminal).
    noise : float
        Probability in ``[0, 1]`` that the move is perpendicular to the intended one (half
        to each side). Default 0.2, or the preset's.
    living_reward : float
        Reward of every move from a non-terminal cell. Default 0, or the preset's.
    gamma : float
        Discount factor. Default 0.9, or the preset's.
    rewards : mapping, optional
        Legend ``{character: reward}`` for terminal cells and for the cliff ``X``; it updates
        the preset's legend, which updates :data:`DEFAULT_REWARDS`.
    reward_mode : {"add", "replace"}
        Whether entering a special cell pays ``living_reward`` plus its reward (``"add"``,
        Russell & Norvig) or its reward alone (``"replace"``). Default ``"add"``, or the
        preset's.

    Presets fix only what their deck fixes; an explicit keyword argument always wins.

    ======== ====== ===== ====== ===== ======= ==========================================
    preset   size   noise living gamma mode    legend
    ======== ====== ===== ====== ===== ======= ==========================================
    book     3x4    0.2   0      0.9   add     ``+`` +1, ``-`` -1 (R&N; CS188's defaults)
    maze     6x9    0     0      0.9   replace ``G`` +100, uniform start (S&B Dyna maze)
    mouse    5x5    0     -1     1     replace ``G`` cheese +100, ``C`` cat -1000
    worked   10x10  0     -1     1     replace ``G`` +10 at (x, y) = (6, 6)
    cliff    4x12   0     -1     1     replace ``X`` -100 (back to S), ``G`` -1
    ======== ====== ===== ====== ===== ======= ==========================================

    Returns
    -------
    GridMDP
        ``P``, ``R`` of shape ``(S, 4, S)`` with ``S = nrow * ncol`` and actions
        ``UP, RIGHT, DOWN, LEFT``. The initial distribution is the ``S`` cell(s), or uniform
        over the free cells when the layout has none. The arrays are dense (``8 S^2 A``
        bytes each): fine for the course's grids, 26 MB at 30x30.

    Raises
    ------
    ValueError
        Unknown preset, ragged layout, unknown character, noise outside [0, 1], a layout
        with no free cell to start from, ...

    Examples
    --------
    Russell & Norvig's values (their figure 17.3) are those of

    >>> mdp = gridworld("book", living_reward=-0.04, gamma=1.0)
    """
    name, layout, noise, living_reward, gamma, legend, reward_mode = _resolve(
        layout, noise, living_reward, gamma, rewards, reward_mode
    )
    grid = _parse_layout(layout)
    legend = _check_legend(legend)
    ck.check_number(living_reward, "living_reward")
    ck.check_kind(reward_mode, ("add", "replace"), "reward_mode")

    nrow, ncol = len(grid), len(grid[0])
    S, A = nrow * ncol, len(ACTIONS)
    chars = np.array(list("".join(grid)))
    known = _RESERVED | set(legend)
    for s, ch in enumerate("".join(grid)):
        if ch not in known:
            r, c = divmod(s, ncol)
            raise ValueError(
                f"unknown layout character {ch!r} at row {r}, column {c}; known: "
                f"'#' wall, '.' free, 'S' start, and the reward legend {sorted(legend)} "
                "(pass rewards={...} to define more)"
            )
    walls = chars == WALL
    cliffs = chars == CLIFF
    exits = ~np.isin(chars, [WALL, FREE, START, CLIFF])  # terminal cells of the legend
    terminal = walls | exits

    starts = chars == START
    if not starts.any():
        starts = chars == FREE
    if not starts.any():
        raise ValueError("the layout has no free cell ('.' or 'S') to start from")
    initial = starts / starts.sum()

    # where each of the 4 moves lands from each cell: blocked by the edge or a wall = stay
    rows, cols = np.divmod(np.arange(S), ncol)
    r2 = rows[:, None] + MOVES[None, :, 0]  # (S, 4)
    c2 = cols[:, None] + MOVES[None, :, 1]
    inside = (r2 >= 0) & (r2 < nrow) & (c2 >= 0) & (c2 < ncol)
    dest = np.where(inside, np.clip(r2, 0, nrow - 1) * ncol + np.clip(c2, 0, ncol - 1), -1)
    dest = np.where((dest < 0) | walls[np.maximum(dest, 0)], np.arange(S)[:, None], dest)

    # reward of each move (s, direction): living reward, and the legend's on entering
    special = np.array([legend.get(ch, 0.0) for ch in chars])  # (S,) reward of entering
    is_special = (exits | cliffs)[dest]
    base = np.full((S, A), living_reward)
    if reward_mode == "add":
        move_reward = base + np.where(is_special, special[dest], 0.0)
    else:
        move_reward = np.where(is_special, special[dest], base)

    # T[s, d, s2]: where the move in direction d takes the agent (a cliff: the start)
    T = np.zeros((S, A, S))
    T[np.arange(S)[:, None], np.arange(A)[None, :], dest] = 1.0
    T[cliffs[dest]] = initial

    # W[a, d]: probability that action a moves in direction d
    W = np.zeros((A, A))
    for a in range(A):
        W[a, a] += 1.0 - noise
        W[a, (a + 1) % A] += noise / 2
        W[a, (a - 1) % A] += noise / 2
    P = np.einsum("ad,sdt->sat", W, T)
    # R(s, a, s2) = E[reward | s, a, s2]: different directions reaching the same s2 share a
    # reward, except a cliff's teleport onto the start next to an ordinary step onto it
    PR = np.einsum("ad,sdt,sd->sat", W, T, move_reward)
    R = np.where(P > 0, PR / np.where(P > 0, P, 1.0), 0.0)

    # terminal cells (walls included) are absorbing and pay nothing
    P[terminal] = 0.0
    idx = np.flatnonzero(terminal)
    P[idx, :, idx] = 1.0
    R[terminal] = 0.0

    return GridMDP(
        P, R, gamma, grid=grid, cell_rewards=legend, noise=noise, living_reward=living_reward,
        reward_mode=reward_mode, terminal=terminal, initial=initial, name=name,
    )


# -- the environment -----------------------------------------------------------------------
class GridWorldEnv(TabularEnv):
    """A gridworld of the lecture decks as a Gymnasium environment.

    ## Description
    The agent moves on a grid of free cells, walls, a start, terminal cells (goals, pits,
    cheese, cats) and cliffs, as described in :func:`gridworld`. With ``noise > 0`` the agent
    slips: it moves perpendicular to the intended direction with probability ``noise`` (half
    to each side). Moves into a wall or off the grid leave it in place.

    Registered ids: ``rl101/GridWorld-v0`` (any layout, ``layout="book"`` by default),
    ``rl101/BookGrid-v0``, ``rl101/Maze-v0``, ``rl101/MouseCheeseCat-v0``,
    ``rl101/WorkedGrid-v0``, ``rl101/CliffWalking-v0``.

    ## Action Space
    ``Discrete(4)``: ``0`` North (up), ``1`` East (right), ``2`` South (down), ``3`` West
    (left), the order of Gymnasium's CliffWalking.

    ## Observation Space
    ``Discrete(nrow * ncol)``: ``row * ncol + col``, row 0 at the top. Walls are states too
    (terminal, never entered).

    ## Starting State
    The ``S`` cell; uniform over the free cells if the layout has none (the maze).

    ## Rewards
    ``living_reward`` per move from a non-terminal cell; entering a terminal or cliff cell pays
    its legend reward, in addition (``reward_mode="add"``) or instead (``"replace"``). E.g.
    the cliff preset: -1 per step, -100 for stepping into the cliff.

    ## Episode End
    - Termination: the agent enters a terminal cell (goal, pit, cheese, cat).
    - Truncation: ``max_episode_steps`` of the registration, several times the mean length
      of a uniformly random walk: 200 (book, mouse), 2000 (worked), 5000 (maze), 10000
      (cliff, where a random walk keeps falling back to the start: 6453 steps on average;
      Gymnasium's CliffWalking-v1 has no limit), 1000 for ``rl101/GridWorld-v0``.

    ## Arguments
    ``gym.make("rl101/GridWorld-v0", layout=[...], noise=0.2, living_reward=0.0, gamma=0.9,
    rewards={"G": 1}, reward_mode="add", render_mode="ansi")`` (see :func:`gridworld`; the
    discount is kept in ``env.unwrapped.mdp.gamma`` for model-based code).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        layout: str | Sequence[str] = "book",
        *,
        noise: float = _NOISE,
        living_reward: float = _LIVING,
        gamma: float = _GAMMA,
        rewards: Mapping[str, float] | None = None,
        reward_mode: Literal["add", "replace"] = _MODE,
    ) -> None:
        mdp = gridworld(layout, noise=noise, living_reward=living_reward, gamma=gamma,
                        rewards=rewards, reward_mode=reward_mode)
        super().__init__(mdp, render_mode=render_mode)
