"""The lecture decks' environments, as :class:`~rl101.mdp.MDP` objects and Gymnasium envs.

MDP factories (the public API contract):

* :func:`little_mdp` -- the SCOOL deck's 3-state MDP, ``gamma = 0.9``;
* :func:`dice21` -- "21 with a dice", ``gamma = 1``;
* :func:`gridworld` -- a gridworld from a preset name (:data:`PRESETS`: ``"book"``,
  ``"maze"``, ``"mouse"``, ``"worked"``, ``"cliff"``) or a text layout.

Gridworld actions, one order everywhere: ``UP = 0`` (N), ``RIGHT = 1`` (E), ``DOWN = 2`` (S),
``LEFT = 3`` (W); ``ACTIONS = ("N", "E", "S", "W")``.

Environments: :class:`TabularEnv` wraps any MDP (:func:`make_env`), exposing Gymnasium's
toy-text table ``env.P[s][a] -> [(prob, s2, reward, terminated)]``. Importing this package
registers

====================================  =============================================
id                                    environment
====================================  =============================================
``rl101/LittleMDP-v0``                :func:`little_mdp` (100 steps per episode)
``rl101/Dice21-v0``                   :func:`dice21`
``rl101/GridWorld-v0``                :func:`gridworld` (kwargs: ``layout``, ...)
``rl101/BookGrid-v0``                 ``gridworld("book")``
``rl101/Maze-v0``                     ``gridworld("maze")``
``rl101/MouseCheeseCat-v0``           ``gridworld("mouse")``
``rl101/WorkedGrid-v0``               ``gridworld("worked")``
``rl101/CliffWalking-v0``             ``gridworld("cliff")``
``rl101/RandomWalk5-v0``              :func:`random_walk` ``(5)`` (Sutton & Barto 6.2)
``rl101/RandomWalk19-v0``             :func:`random_walk` ``(19)`` (Sutton & Barto 7.1)
``rl101/RandomWalk1000-v0``           :func:`~rl101.envs.approx.random_walk_1000`
                                      (Sutton & Barto 9.1)
``rl101/ShortCorridor-v0``            :func:`short_corridor` (Sutton & Barto 13.1)
``rl101/WindyGridworld-v0``           :func:`windy_gridworld` (Sutton & Barto 6.5)
``rl101/MaximizationBias-v0``         :func:`maximization_bias` (Sutton & Barto 6.7)
``rl101/PerceptualMaze-v0``           :class:`PerceptualMazeEnv` (the SCOOL deck's maze,
                                      4-neighbour perception; not tabular: no ``P``)
====================================  =============================================

:data:`ENV_IDS` lists the tabular ones (each has ``env.unwrapped.mdp`` and ``P``);
:data:`PARTIAL_ENV_IDS` the partially observed ones. The SCOOL deck's non-stationary maze
experiments: :func:`maze_schedule` (an ``episode -> env`` callable for the learners),
:data:`MAZE_VARIANTS`, :func:`maze_mdp` (the fully observed maze), :class:`EnvSchedule`.

``gym.make("rl101/BookGrid-v0")`` needs ``import rl101.envs`` first (or the id
``"rl101.envs:rl101/BookGrid-v0"``). Behind ``gym.make``'s wrappers, read the table as
``env.unwrapped.P``.
"""

from __future__ import annotations

import gymnasium

from rl101.envs.classic import ROLL, STOP, Dice21Env, LittleMDPEnv, dice21, little_mdp
from rl101.envs.corridor import CORRIDOR_FEATURES, ShortCorridorEnv, corridor_value, short_corridor
from rl101.envs.gridworld import (
    ACTION_NAMES,
    ACTIONS,
    ARROWS,
    CLIFF,
    DEFAULT_REWARDS,
    DOWN,
    EAST,
    FREE,
    LEFT,
    MOVES,
    NORTH,
    PRESETS,
    RIGHT,
    SOUTH,
    START,
    UP,
    WALL,
    WEST,
    GridMDP,
    GridPreset,
    GridWorldEnv,
    grid_values_to_array,
    gridworld,
    policy_arrows,
)
from rl101.envs.maze import (
    MAZE_VARIANTS,
    PERCEPTIONS,
    EnvSchedule,
    PerceptualMazeEnv,
    maze_layout,
    maze_mdp,
    maze_schedule,
)
from rl101.envs.tabular import TabularEnv, make_env, transition_table
from rl101.envs.walks import RandomWalkEnv, random_walk, random_walk_values
from rl101.envs import games  # noqa: E402  (chapter 11; registers rl101/TicTacToe-v0, ConnectFour-v0)
from rl101.envs.windy import (
    WINDY_WIND,
    MaximizationBiasEnv,
    WindyGridworldEnv,
    maximization_bias,
    windy_gridworld,
)

__all__ = [
    "ACTIONS",
    "CORRIDOR_FEATURES",
    "ACTION_NAMES",
    "ARROWS",
    "CLIFF",
    "DEFAULT_REWARDS",
    "DOWN",
    "EAST",
    "ENV_IDS",
    "FREE",
    "LEFT",
    "MAZE_VARIANTS",
    "MOVES",
    "NORTH",
    "PARTIAL_ENV_IDS",
    "PERCEPTIONS",
    "PRESETS",
    "RIGHT",
    "ROLL",
    "SOUTH",
    "START",
    "STOP",
    "UP",
    "WALL",
    "WEST",
    "WINDY_WIND",
    "Dice21Env",
    "EnvSchedule",
    "GridMDP",
    "GridPreset",
    "GridWorldEnv",
    "LittleMDPEnv",
    "MaximizationBiasEnv",
    "PerceptualMazeEnv",
    "RandomWalkEnv",
    "ShortCorridorEnv",
    "TabularEnv",
    "WindyGridworldEnv",
    "dice21",
    "grid_values_to_array",
    "gridworld",
    "little_mdp",
    "make_env",
    "maximization_bias",
    "maze_layout",
    "maze_mdp",
    "maze_schedule",
    "corridor_value",
    "policy_arrows",
    "random_walk",
    "random_walk_values",
    "short_corridor",
    "transition_table",
    "windy_gridworld",
]

_GRID = "rl101.envs.gridworld:GridWorldEnv"

#: Every tabular id this package registers -> the ``gymnasium.register`` arguments.
ENV_IDS: dict[str, dict] = {
    "rl101/LittleMDP-v0": {
        "entry_point": "rl101.envs.classic:LittleMDPEnv", "max_episode_steps": 100,
    },
    "rl101/Dice21-v0": {"entry_point": "rl101.envs.classic:Dice21Env"},
    "rl101/GridWorld-v0": {
        "entry_point": _GRID, "kwargs": {"layout": "book"}, "max_episode_steps": 1000,
    },
    **{
        f"rl101/{name}-v0": {
            "entry_point": _GRID,
            "kwargs": {"layout": preset},
            "max_episode_steps": PRESETS[preset].max_episode_steps,
        }
        for name, preset in [
            ("BookGrid", "book"),
            ("Maze", "maze"),
            ("MouseCheeseCat", "mouse"),
            ("WorkedGrid", "worked"),
            ("CliffWalking", "cliff"),
        ]
    },
    "rl101/RandomWalk5-v0": {
        "entry_point": "rl101.envs.walks:RandomWalkEnv", "kwargs": {"n": 5},
    },
    "rl101/RandomWalk19-v0": {
        "entry_point": "rl101.envs.walks:RandomWalkEnv", "kwargs": {"n": 19},
    },
    "rl101/RandomWalk1000-v0": {"entry_point": "rl101.envs.approx:RandomWalk1000Env"},
    "rl101/ShortCorridor-v0": {
        "entry_point": "rl101.envs.corridor:ShortCorridorEnv", "max_episode_steps": 1000,
    },
    "rl101/WindyGridworld-v0": {
        "entry_point": "rl101.envs.windy:WindyGridworldEnv", "max_episode_steps": 10_000,
    },
    "rl101/MaximizationBias-v0": {"entry_point": "rl101.envs.windy:MaximizationBiasEnv"},
}

#: Registered environments that are not tabular MDPs (no ``mdp``, no ``P`` table).
PARTIAL_ENV_IDS: dict[str, dict] = {
    "rl101/PerceptualMaze-v0": {
        "entry_point": "rl101.envs.maze:PerceptualMazeEnv", "max_episode_steps": 5000,
    },
}


# Register ENV_IDS and PARTIAL_ENV_IDS with Gymnasium, skipping ids already registered (a module
# reload or a second import must not warn about re-registration).
for _env_id, _kwargs in {**ENV_IDS, **PARTIAL_ENV_IDS}.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, **_kwargs)
del _env_id, _kwargs
