r"""The SCOOL deck's maze escape: a partially observed maze, its non-stationary variants, and
environments that change at a given episode.

"Goal: reach the green cell from any location. We use an extremely basic Q-Learning. Has a
very local perception: sees only the 4 neighboring cells. Gets r = 100 when reaching the goal,
0 otherwise." Then "Q-Learning continuously adapts to its environment": the goal moves nearby
(at episode 60), the goal moves farther away, a wall blocks the learned path (at episode 180).

* :class:`PerceptualMazeEnv` (``rl101/PerceptualMaze-v0``): the agent observes only which of
  its 4 neighbouring cells are blocked, a 4-bit code (``Discrete(16)``); its position is
  hidden. Many cells look alike (perceptual aliasing), so the learned behaviour is a reactive
  rule "in this surrounding, go that way", as in the deck.
* :func:`maze_mdp`: the same maze fully observed (state = position), a
  :class:`~rl101.envs.gridworld.GridMDP` (the ``"maze"`` preset for ``variant="original"``).
* :data:`MAZE_VARIANTS` and :func:`maze_schedule`: the deck's changes, and a callable
  ``episode -> env`` that switches environment at a given episode, which every learner of
  :mod:`rl101.control` and :mod:`rl101.traces` accepts as its ``env``.
* :class:`EnvSchedule`: any piecewise-constant sequence of environments.

The maze is Sutton & Barto's Dyna maze (example 8.1, 6 x 9), whose text layout is
:data:`rl101.envs.PRESETS` ``["maze"]``; the deck's figures are lost in the text version, so
the variants' cells are our choice, documented in :data:`MAZE_VARIANTS`.

References: the SCOOL deck (P. Preux), "Q-Learning in action: escaping a maze" and "Q-Learning
continuously adapts to its environment"; Sutton & Barto (2018), examples 8.1-8.3 (the Dyna,
blocking and shortcut mazes); Whitehead & Ballard (1991) on perceptual aliasing.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping, Sequence
from io import StringIO
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rl101 import _checks as ck
from rl101.envs.gridworld import ACTION_NAMES, MOVES, PRESETS, GridMDP, gridworld
from rl101.envs.tabular import make_env

__all__ = [
    "MAZE_VARIANTS",
    "PERCEPTIONS",
    "EnvSchedule",
    "PerceptualMazeEnv",
    "maze_layout",
    "maze_mdp",
    "maze_schedule",
]

#: The deck's changes of the maze, on the default 6 x 9 layout (row 0 at the top)::
#:
#:     . . . . . . . # G        original: goal G at (0, 8)
#:     . . # . . . . # .        goal_nearby: G moves 2 cells, to (0, 6), on the other side
#:     . . # . . . . # .                     of the wall: the learned approach misses it
#:     . . # . . . . . .        goal_farther: G moves to (5, 0), the far corner
#:     . . . . . # . . .        wall_blocks: G stays; walls at (3, 7) and (4, 7) close the
#:     . . . . . . . . .                     gap the learned path goes through (detour by
#:                                           row 5)
MAZE_VARIANTS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "original": MappingProxyType({"goal": (0, 8), "walls": ()}),
    "goal_nearby": MappingProxyType({"goal": (0, 6), "walls": ()}),
    "goal_farther": MappingProxyType({"goal": (5, 0), "walls": ()}),
    "wall_blocks": MappingProxyType({"goal": (0, 8), "walls": ((3, 7), (4, 7))}),
})

#: What the perceptual agent sees of each neighbouring cell (N, E, S, W, the action order):
#: ``"walls"``: blocked or not, a 4-bit code (``Discrete(16)``); ``"cells"``: free, blocked
#: or the goal, a base-3 code (``Discrete(81)``).
PERCEPTIONS = ("walls", "cells")

_MAX_STEPS = 5000  # as the "maze" preset: a safety net, ~7x a random walk's mean length


def _cell(value, what: str, nrow: int, ncol: int) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a (row, col) pair; got {value!r}") from None
    if not (0 <= r < nrow and 0 <= c < ncol):
        raise ValueError(f"{what} {(r, c)} is outside the {nrow}x{ncol} maze")
    return r, c


def maze_layout(variant: str = "original", *, layout: Sequence[str] | str | None = None,
                goal: tuple[int, int] | None = None,
                walls: Sequence[tuple[int, int]] = ()) -> list[str]:
    """The text layout of a maze variant (rows of ``.``, ``#`` and one ``G``).

    ``variant`` names an entry of :data:`MAZE_VARIANTS` (on the default layout, the
    ``"maze"`` preset). ``layout`` replaces the default (a list of rows or a multi-line
    string, one ``G``); ``goal`` moves the goal and ``walls`` adds wall cells, on top of the
    variant.
    """
    if variant not in MAZE_VARIANTS:
        raise ValueError(f"unknown maze variant {variant!r}; the variants are "
                         f"{sorted(MAZE_VARIANTS)}")
    if layout is None:
        rows = list(PRESETS["maze"].layout)
        spec = MAZE_VARIANTS[variant]
        goal = spec["goal"] if goal is None else goal
        walls = tuple(spec["walls"]) + tuple(walls)
    else:
        if variant != "original":
            raise ValueError("the named variants are defined on the default maze; with a "
                             "custom layout pass goal=(row, col) and walls=[...] instead")
        rows = ([ln.strip() for ln in layout.strip().splitlines()] if isinstance(layout, str)
                else list(layout))
        if not rows or any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("a maze layout is a non-empty list of rows of equal length")
        if "".join(rows).count("G") != 1:
            raise ValueError("a maze layout has exactly one goal cell 'G'")
        if set("".join(rows)) - set(".#G"):
            raise ValueError("a maze layout holds only '.', '#' and one 'G'")
    nrow, ncol = len(rows), len(rows[0])
    grid = [list(r) for r in rows]
    if goal is not None:
        r, c = _cell(goal, "goal", nrow, ncol)
        if grid[r][c] == "#":
            raise ValueError(f"the goal {(r, c)} is on a wall")
        for row in grid:
            for j, ch in enumerate(row):
                if ch == "G":
                    row[j] = "."
        grid[r][c] = "G"
    for w in walls:
        r, c = _cell(w, "wall", nrow, ncol)
        if grid[r][c] == "G":
            raise ValueError(f"the wall {(r, c)} is on the goal")
        grid[r][c] = "#"
    return ["".join(row) for row in grid]


def maze_mdp(variant: str = "original", *, layout=None, goal=None, walls=(),
             goal_reward: float = 100.0, gamma: float = 0.9) -> GridMDP:
    r"""The fully observed maze (state = position) as a gridworld MDP.

    Deterministic moves, reward ``goal_reward`` (100) for entering the goal and 0 otherwise,
    start uniform over the free cells ("from any location"), :math:`\gamma = 0.9` (the
    ``"maze"`` preset's). ``variant="original"`` is ``gridworld("maze")``. Arguments as
    :func:`maze_layout`.
    """
    rows = maze_layout(variant, layout=layout, goal=goal, walls=walls)
    return gridworld(rows, noise=0.0, living_reward=0.0, gamma=gamma,
                     rewards={"G": float(goal_reward)}, reward_mode="replace")


class PerceptualMazeEnv(gym.Env[int, int]):
    """The SCOOL deck's maze, seen only through the 4 neighbouring cells.

    ## Description
    The agent moves deterministically in a maze (default: Sutton & Barto's 6 x 9 Dyna maze,
    the ``"maze"`` preset) and must reach the goal cell from any starting cell. It does not
    observe its position, only its surroundings: which of the cells to the North, East,
    South and West are blocked (a wall or the edge of the grid). Distinct cells with the same
    surroundings look the same, so the task is partially observed.

    ## Action Space
    ``Discrete(4)``: ``0`` North, ``1`` East, ``2`` South, ``3`` West (rl101's order). A move
    into a wall or off the grid leaves the agent in place.

    ## Observation Space
    ``perception="walls"`` (default): ``Discrete(16)``, the code
    ``sum(2**d for d in (N, E, S, W) if that neighbour is blocked)``, e.g. 0 in the open,
    ``1 + 8 = 9`` in a top-left corner. ``perception="cells"``: ``Discrete(81)``,
    ``sum(3**d * k_d)`` with ``k_d`` = 0 free, 1 blocked, 2 the goal (the goal is visible
    from next to it).

    ## Starting State
    Uniform over the free cells (``self.np_random``).

    ## Rewards
    ``goal_reward`` (100) for entering the goal, 0 for every other step.

    ## Episode End
    - Termination: the agent enters the goal.
    - Truncation: ``max_episode_steps`` of the registration (5000).

    ## Information
    ``reset`` and ``step`` return an empty ``info``: the position stays hidden from the
    agent. Displays and figures read it as ``env.unwrapped.position`` (a state index of
    ``env.unwrapped.grid_mdp``, the fully observed maze).

    ## Arguments
    ``gym.make("rl101/PerceptualMaze-v0", variant="original", perception="walls",
    goal_reward=100.0, layout=None, goal=None, walls=(), render_mode=None)``; ``variant`` one
    of :data:`MAZE_VARIANTS` (``"goal_nearby"``, ``"goal_farther"``, ``"wall_blocks"``).
    To switch variant at an episode, use :func:`maze_schedule`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, variant: str = "original", *,
                 perception: str = "walls", goal_reward: float = 100.0,
                 layout: Sequence[str] | str | None = None,
                 goal: tuple[int, int] | None = None,
                 walls: Sequence[tuple[int, int]] = ()) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None; got {render_mode!r}")
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}; got {perception!r}")
        self.variant = variant
        self.perception = perception
        self.render_mode = render_mode
        self.grid_mdp = maze_mdp(variant, layout=layout, goal=goal, walls=walls,
                                 goal_reward=goal_reward)
        mdp = self.grid_mdp
        S = mdp.n_states
        # deterministic moves: next cell and reward of each (cell, action)
        self._next = mdp.P.argmax(axis=2)  # (S, 4)
        self._reward = mdp.R[np.arange(S)[:, None], np.arange(4)[None, :], self._next]
        self._goal = mdp.exits.copy()
        self._starts = np.flatnonzero(mdp.initial > 0)
        # what each cell looks like
        rows, cols = np.divmod(np.arange(S), mdp.ncol)
        base = 2 if perception == "walls" else 3
        code = np.zeros(S, dtype=np.int64)
        for d, (dr, dc) in enumerate(MOVES):
            r2, c2 = rows + dr, cols + dc
            inside = (r2 >= 0) & (r2 < mdp.nrow) & (c2 >= 0) & (c2 < mdp.ncol)
            nb = np.where(inside, np.clip(r2, 0, mdp.nrow - 1) * mdp.ncol
                          + np.clip(c2, 0, mdp.ncol - 1), 0)
            blocked = ~inside | mdp.walls[nb]
            k = blocked.astype(np.int64)
            if perception == "cells":
                k = np.where(inside & self._goal[nb], 2, k)
            code += k * base**d
        self._observation = code.tolist()
        self.observation_space = spaces.Discrete(base**4)
        self.action_space = spaces.Discrete(4)
        self.position: int | None = None
        self.lastaction: int | None = None

    def observe(self, position: int) -> int:
        """The observation of the agent standing in cell ``position`` (a state of
        ``grid_mdp``)."""
        return self._observation[int(position)]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[int, dict]:
        """Put the agent in a uniformly drawn free cell; return its observation."""
        super().reset(seed=seed)
        self.position = int(self._starts[self.np_random.integers(len(self._starts))])
        self.lastaction = None
        return self._observation[self.position], {}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict]:
        """Move; return ``(observation, reward, terminated, False, {})``."""
        if self.position is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..3; got {action!r}")
        a = int(action)
        s = self.position
        s2 = int(self._next[s, a])
        self.position = s2
        self.lastaction = a
        return (self._observation[s2], float(self._reward[s, a]), bool(self._goal[s2]), False,
                {})

    def render(self) -> str | np.ndarray | None:
        """The maze with the agent (its hidden position) drawn."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'You can specify the render_mode at initialization, e.g. gym.make('
                '"rl101/PerceptualMaze-v0", render_mode="rgb_array")'
            )
            return None
        if self.render_mode == "ansi":
            out = StringIO()
            out.write(self.grid_mdp.render_ansi(self.position))
            if self.position is not None:
                out.write(f"  sees {self._observation[self.position]}")
                if self.lastaction is not None:
                    out.write(f" ({ACTION_NAMES[self.lastaction]})")
                out.write("\n")
            return out.getvalue()
        return self.grid_mdp.render_rgb(self.position)


class EnvSchedule:
    """A piecewise-constant sequence of environments: a callable ``episode -> env``.

    ``EnvSchedule({0: env_a, 60: env_b})`` returns ``env_a`` for episodes 0..59 and ``env_b``
    from episode 60 on. Pass it as the ``env`` of any learner of :mod:`rl101.control`,
    :mod:`rl101.traces` or :mod:`rl101.td`; each env object is reset with a seed from the
    learner's ``rng`` the first time it is used.

    Raises ``ValueError`` if episode 0 has no environment, a key is negative, or a value is
    not a ``gymnasium.Env``.
    """

    def __init__(self, changes: Mapping[int, gym.Env]) -> None:
        if not isinstance(changes, Mapping):
            raise TypeError("EnvSchedule needs a non-empty mapping {first episode: env}")
        if not changes:
            raise ValueError("EnvSchedule needs a non-empty mapping {first episode: env}")
        items = sorted((int(k), v) for k, v in changes.items())
        if items[0][0] != 0:
            raise ValueError("EnvSchedule needs an environment for episode 0")
        for k, env in items:
            if k < 0:
                raise ValueError(f"episode indices are non-negative; got {k}")
            if not isinstance(env, gym.Env):
                raise TypeError(f"the environment from episode {k} is "
                                 f"{type(env).__name__}, not a gymnasium.Env")
        self.starts = [k for k, _ in items]
        self.envs = [v for _, v in items]

    def __call__(self, episode: int) -> gym.Env:
        return self.envs[bisect_right(self.starts, int(episode)) - 1]

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}: {getattr(e, 'spec', None) and e.spec.id or type(e).__name__}"
                          for k, e in zip(self.starts, self.envs, strict=True))
        return f"EnvSchedule({{{parts}}})"

    def close(self) -> None:
        for env in self.envs:
            env.close()


def maze_schedule(variant: str, switch_episode: int, *, observation: str = "perceptual",
                  perception: str = "walls", goal_reward: float = 100.0,
                  max_episode_steps: int = _MAX_STEPS) -> EnvSchedule:
    """The original maze until ``switch_episode``, then ``variant``: the deck's
    non-stationary experiments.

    ``maze_schedule("goal_nearby", 60)`` (the goal moves at episode 60),
    ``maze_schedule("goal_farther", 60)``, ``maze_schedule("wall_blocks", 180)``.

    Parameters
    ----------
    variant : str
        A key of :data:`MAZE_VARIANTS` (``"original"`` gives a stationary schedule).
    switch_episode : int
        The first episode in the changed maze (> 0).
    observation : {"perceptual", "position"}
        :class:`PerceptualMazeEnv` (the deck's agent) or the fully observed
        :func:`maze_mdp` (state = position).
    perception : {"walls", "cells"}
        For ``observation="perceptual"``.
    goal_reward : float
    max_episode_steps : int
        Each environment is wrapped in a ``TimeLimit`` of this many steps.

    Returns
    -------
    EnvSchedule
        ``{0: original, switch_episode: variant}``.
    """
    ck.check_positive_int(switch_episode, "switch_episode", "maze_schedule")
    ck.check_kind(observation, ("perceptual", "position"), "observation", "maze_schedule")
    if variant not in MAZE_VARIANTS:
        raise ValueError(f"unknown maze variant {variant!r}; the variants are "
                         f"{sorted(MAZE_VARIANTS)}")

    def build(v: str) -> gym.Env:
        if observation == "perceptual":
            env = PerceptualMazeEnv(variant=v, perception=perception, goal_reward=goal_reward)
        else:
            env = make_env(maze_mdp(v, goal_reward=goal_reward))
        return gym.wrappers.TimeLimit(env, max_episode_steps=int(max_episode_steps))

    return EnvSchedule({0: build("original"), int(switch_episode): build(variant)})
