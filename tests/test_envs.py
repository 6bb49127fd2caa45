"""Tests of rl101.envs: the decks' MDPs, the gridworlds, the Gymnasium environments.

Solvers are written inline (a linear solve, a value-iteration loop) so that these tests do
not depend on rl101.dp.
"""

from __future__ import annotations

import random
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

from rl101 import envs
from rl101.envs import DOWN, LEFT, RIGHT, UP
from rl101.mdp import MDP, from_gymnasium, random_mdp

PRESET_NAMES = ["book", "maze", "mouse", "worked", "cliff"]


# -- helpers -------------------------------------------------------------------------------
def value_iteration(mdp: MDP, tol: float = 1e-12, max_iter: int = 100_000):
    """Plain value iteration (V = 0 on terminal states); returns (V, Q)."""
    V = np.zeros(mdp.n_states)
    for _ in range(max_iter):
        Q = mdp.backup(V)
        V_new = np.where(mdp.terminal, 0.0, Q.max(axis=1))
        if np.max(np.abs(V_new - V)) < tol:
            return V_new, mdp.backup(V_new)
        V = V_new
    raise AssertionError("value iteration did not converge")


def latest_id(prefix: str) -> str:
    """The highest registered version of a Gymnasium id (Taxi-v4 in Gymnasium 1.4)."""
    ids = [k for k in gym.registry if k.startswith(prefix + "-v")]
    assert ids, f"Gymnasium registers no {prefix} environment"
    return max(ids, key=lambda k: int(k.rsplit("-v", 1)[1]))


def assert_same_mdp(a: MDP, b: MDP) -> None:
    assert a.shape == b.shape
    assert_allclose(a.dense_P(), b.dense_P(), atol=1e-12)
    assert_allclose(a.dense_R(), b.dense_R(), atol=1e-9)
    assert_allclose(a.r, b.r, atol=1e-9)
    assert_array_equal(a.terminal, b.terminal)
    assert_allclose(a.initial, b.initial, atol=1e-12)


# -- the action order ----------------------------------------------------------------------
def test_action_order_matches_gymnasium_cliffwalking():
    from gymnasium.envs.toy_text import cliffwalking

    assert (UP, RIGHT, DOWN, LEFT) == (0, 1, 2, 3)
    assert (cliffwalking.UP, cliffwalking.RIGHT, cliffwalking.DOWN, cliffwalking.LEFT) == (
        UP, RIGHT, DOWN, LEFT
    )
    assert envs.ACTIONS == ("N", "E", "S", "W")
    assert (envs.NORTH, envs.EAST, envs.SOUTH, envs.WEST) == (UP, RIGHT, DOWN, LEFT)
    assert_array_equal(envs.MOVES, [[-1, 0], [0, 1], [1, 0], [0, -1]])
    assert envs.gridworld("book").actions == ["N", "E", "S", "W"]


# -- the little MDP ------------------------------------------------------------------------
def test_little_mdp_uniform_policy_matches_the_deck():
    mdp = envs.little_mdp()
    assert mdp.shape == (3, 3)
    assert mdp.gamma == 0.9
    assert mdp.actions == ["a", "b", "c"]
    assert not mdp.terminal.any()
    assert set(np.unique(mdp.P)) == {0.0, 1.0}  # deterministic
    P_pi = mdp.P.mean(axis=1)  # uniform policy
    r_pi = mdp.r.mean(axis=1)
    A = np.eye(3) - 0.9 * P_pi
    assert_allclose(A, [[0.4, -0.3, 0.0], [-0.3, 0.7, -0.3], [-0.3, 0.0, 0.4]], atol=1e-12)
    assert_allclose(r_pi, [0.0, 0.0, 1 / 3], atol=1e-12)
    V = np.linalg.solve(A, r_pi)
    assert_allclose(np.round(V, 2), [0.61, 0.82, 1.29])


def test_little_mdp_transitions_and_reward():
    mdp = envs.little_mdp()
    nxt = mdp.P.argmax(axis=2)
    assert_array_equal(nxt, [[1, 0, 0], [2, 1, 0], [0, 2, 2]])
    # every transition returns 0 except 2 -> 0
    expected = np.zeros((3, 3))
    expected[2, 0] = 1.0
    assert_allclose(mdp.r, expected)


# -- 21 with a dice ------------------------------------------------------------------------
def test_dice21_structure():
    mdp = envs.dice21()
    roll, stop = envs.ROLL, envs.STOP
    assert mdp.shape == (22, 2)
    assert mdp.gamma == 1.0
    assert mdp.actions == ["roll", "stop"]
    assert mdp.states[0] == "score 1" and mdp.states[20] == "score 21" and mdp.states[21] == "end"
    assert_array_equal(np.flatnonzero(mdp.terminal), [21])
    assert_allclose(mdp.initial, np.r_[np.full(6, 1 / 6), np.zeros(16)])
    # rolling: each face 1/6; busting goes to "end"
    assert_allclose(mdp.P[0, roll, 1:7], np.full(6, 1 / 6))  # score 1 -> 2..7
    assert_allclose(mdp.P[19, roll, [20, 21]], [1 / 6, 5 / 6])  # score 20: 21, or bust 5/6
    assert_allclose(mdp.P[20, roll, 21], 1.0)  # score 21 always busts
    bust = mdp.P[:21, roll, 21]
    assert_allclose(bust, np.clip(np.arange(1, 22) - 15, 0, 6) / 6)  # scores 16.. can bust
    assert_allclose(mdp.r[:21, roll], 0.0)
    # stopping pays the score and ends the game
    assert_allclose(mdp.P[:21, stop, 21], 1.0)
    assert_allclose(mdp.r[:21, stop], np.arange(1, 22))
    # stopping at once is worth the mean of the first roll
    assert_allclose(mdp.initial @ np.r_[mdp.r[:21, stop], 0.0], 3.5)


# -- gridworld presets ---------------------------------------------------------------------
def test_book_grid_layout_and_defaults():
    mdp = envs.gridworld("book")
    assert (mdp.nrow, mdp.ncol) == (3, 4)
    assert mdp.shape == (12, 4)
    assert (mdp.noise, mdp.living_reward, mdp.gamma) == (0.2, 0.0, 0.9)  # CS188's defaults
    wall = mdp.state_xy(2, 2, base=1)
    goal, pit, start = (mdp.state_xy(4, 3, base=1), mdp.state_xy(4, 2, base=1),
                        mdp.state_xy(1, 1, base=1))
    assert (wall, goal, pit, start) == (5, 3, 7, 8)
    assert_array_equal(np.flatnonzero(mdp.walls), [wall])
    assert_array_equal(np.flatnonzero(mdp.exits), [goal, pit])
    assert_array_equal(np.flatnonzero(mdp.terminal), [goal, wall, pit])
    assert_allclose(mdp.initial, np.eye(12)[start])
    assert mdp.cell(start) == (2, 0) and mdp.state(2, 0) == start
    assert mdp.xy(start, base=1) == (1, 1)
    # terminal rewards, paid on entering
    three_three = mdp.state_xy(3, 3, base=1)
    assert_allclose(mdp.R[three_three, RIGHT, goal], 1.0)
    assert_allclose(mdp.R[mdp.state_xy(4, 1, base=1), UP, pit], -1.0)


def test_book_grid_noise_structure():
    mdp = envs.gridworld("book")
    s11 = mdp.state_xy(1, 1, base=1)
    north = mdp.P[s11, UP]
    expected = np.zeros(12)
    expected[mdp.state_xy(1, 2, base=1)] = 0.8  # up
    expected[mdp.state_xy(2, 1, base=1)] = 0.1  # slips right
    expected[s11] = 0.1  # slips left into the edge: stays
    assert_allclose(north, expected)
    # next to the wall: (2, 1) moving North bumps into it with probability 0.8
    s21 = mdp.state_xy(2, 1, base=1)
    assert_allclose(mdp.P[s21, UP, s21], 0.8)
    assert_allclose(mdp.P[s21, UP, [s11, mdp.state_xy(3, 1, base=1)]], [0.1, 0.1])
    # terminals and the wall are absorbing with zero reward
    for s in np.flatnonzero(mdp.terminal):
        assert_allclose(mdp.P[s, :, s], 1.0)
        assert_allclose(mdp.R[s], 0.0)


def test_book_grid_path_probability_0_32776():
    """[Up, Up, Right, Right, Right] from (1, 1) ends in +1 w.p. 0.8^5 + 0.1^4 0.8."""
    mdp = envs.gridworld("book")
    dist = np.eye(mdp.n_states)[mdp.state_xy(1, 1, base=1)]
    for a in [UP, UP, RIGHT, RIGHT, RIGHT]:
        dist = dist @ mdp.P[:, a, :]
    assert_allclose(dist[mdp.state_xy(4, 3, base=1)], 0.8**5 + 0.1**4 * 0.8, rtol=1e-12)
    assert_allclose(0.8**5 + 0.1**4 * 0.8, 0.32776)


def test_book_grid_russell_norvig_values():
    mdp = envs.gridworld("book", living_reward=-0.04, gamma=1.0)
    V, Q = value_iteration(mdp)
    rn = {(1, 1): 0.705, (1, 2): 0.762, (1, 3): 0.812, (2, 3): 0.868, (3, 3): 0.918,
          (3, 1): 0.611, (4, 1): 0.388, (3, 2): 0.660, (2, 1): 0.655}
    for (x, y), value in rn.items():
        assert_allclose(round(V[mdp.state_xy(x, y, base=1)], 3), value, err_msg=f"({x},{y})")
    # the topic notes' printout of the same run
    table = mdp.as_grid(V, terminal_rewards=True)
    assert_allclose(np.nan_to_num(np.round(table, 1)),
                    [[0.8, 0.9, 0.9, 1.0], [0.8, 0.0, 0.7, -1.0], [0.7, 0.7, 0.6, 0.4]])
    pi = Q.argmax(axis=1)
    assert mdp.policy_arrows(pi, letters=True) == ["E E E +", "N # N -", "N W W W"]
    assert envs.policy_arrows(mdp, pi) == ["→ → → +", "↑ # ↑ -", "↑ ← ← ←"]


def test_maze_preset():
    mdp = envs.gridworld("maze")
    assert (mdp.nrow, mdp.ncol) == (6, 9)
    walls = {(1, 2), (2, 2), (3, 2), (4, 5), (0, 7), (1, 7), (2, 7)}  # Sutton & Barto fig. 8.2
    assert {mdp.cell(s) for s in np.flatnonzero(mdp.walls)} == walls
    goal = mdp.state(0, 8)
    assert_array_equal(np.flatnonzero(mdp.exits), [goal])
    assert mdp.noise == 0.0 and mdp.living_reward == 0.0
    assert set(np.unique(mdp.P)) == {0.0, 1.0}
    assert_allclose(mdp.R[mdp.state(1, 8), UP, goal], 100.0)
    assert_allclose(mdp.r[~mdp.terminal].sum(), 100.0)  # the single rewarding move
    free = ~mdp.terminal
    assert_allclose(mdp.initial, free / free.sum())  # "from any location": 46 cells
    assert free.sum() == 46


def test_mouse_preset():
    mdp = envs.gridworld("mouse")
    assert (mdp.nrow, mdp.ncol) == (5, 5)
    assert (mdp.noise, mdp.living_reward, mdp.gamma) == (0.0, -1.0, 1.0)
    cheese = [s for s in range(25) if mdp.chars[s] == "G"]
    cats = [s for s in range(25) if mdp.chars[s] == "C"]
    assert len(cheese) == 1 and len(cats) == 2
    assert_array_equal(np.flatnonzero(mdp.exits), sorted(cheese + cats))
    # the deck's walk along the bottom row: -1, -1, then the cat pays -1000 (not -1001)
    s = mdp.state(4, 0)
    assert mdp.initial[s] == 1.0
    for reward in (-1.0, -1.0, -1000.0):
        s2 = int(mdp.P[s, RIGHT].argmax())
        assert_allclose(mdp.R[s, RIGHT, s2], reward)
        s = s2
    assert_allclose(mdp.R[mdp.state(3, 4), DOWN, cheese[0]], 100.0)
    V, _ = value_iteration(mdp)
    assert_allclose(V[mdp.state(4, 0)], 100.0 - 5)  # six moves around the cat


def test_worked_grid_matches_the_decks_q_table():
    mdp = envs.gridworld("worked")
    assert (mdp.nrow, mdp.ncol) == (10, 10)
    assert (mdp.noise, mdp.living_reward, mdp.gamma) == (0.0, -1.0, 1.0)
    assert_array_equal(np.flatnonzero(mdp.exits), [mdp.state_xy(6, 6)])
    assert mdp.initial[mdp.state_xy(0, 0)] == 1.0
    assert mdp.xy(mdp.state_xy(5, 6)) == (5, 6)
    _, Q = value_iteration(mdp)
    n, e = UP, RIGHT
    # converged entries of the deck's "Q values for a sample optimal path"
    path = {((2, 2), n): 3.0, ((2, 3), e): 4.0, ((3, 3), n): 5.0, ((3, 4), e): 6.0,
            ((4, 4), e): 7.0, ((5, 4), n): 8.0, ((5, 5), n): 9.0, ((5, 6), e): 10.0}
    for ((x, y), a), q in path.items():
        assert_allclose(Q[mdp.state_xy(x, y), a], q, err_msg=f"Q(({x},{y}), {envs.ACTIONS[a]})")
    # the deck's single Q-learning step: (5,5) North -> (5,6), r = -1; 8.250 -> 8.325
    env = envs.make_env(mdp)
    env.reset(seed=0)
    env.s = mdp.state_xy(5, 5)
    s2, r, terminated, truncated, _ = env.step(UP)
    assert (s2, r, terminated, truncated) == (mdp.state_xy(5, 6), -1.0, False, False)
    assert_allclose(8.250 + 0.1 * (r + 1.0 * Q[s2].max() - 8.250), 8.325)


def test_cliff_preset_is_gymnasiums_cliff_walking():
    mdp = envs.gridworld("cliff")
    assert (mdp.nrow, mdp.ncol) == (4, 12)
    theirs = from_gymnasium(gym.make(latest_id("CliffWalking")), gamma=1.0)
    assert_same_mdp(mdp, theirs)
    start = mdp.state(3, 0)
    # stepping into the cliff pays -100 and sends the agent back to the start, not terminal
    assert_allclose(mdp.P[start, RIGHT, start], 1.0)
    assert_allclose(mdp.R[start, RIGHT, start], -100.0)
    assert mdp.cliffs.sum() == 10 and not mdp.terminal[mdp.cliffs].any()
    V, _ = value_iteration(mdp)
    assert_allclose(V[start], -13.0)  # the optimal path along the cliff edge


def test_noisy_cliff_teleports_to_the_start():
    mdp = envs.gridworld(["...", "SXG"], noise=0.2, living_reward=-1.0,
                         rewards={"G": 0.0, "X": -10.0}, reward_mode="replace")
    s = mdp.state(0, 1)  # above the cliff, moving South
    start = mdp.state(1, 0)
    assert_allclose(mdp.P[s, DOWN, start], 0.8)  # the cliff sends it back to S
    assert_allclose(mdp.R[s, DOWN, start], -10.0)
    assert_allclose(mdp.P[s, DOWN, [mdp.state(0, 0), mdp.state(0, 2)]], [0.1, 0.1])
    assert_allclose(mdp.r[s, DOWN], 0.8 * -10.0 + 0.2 * -1.0)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_presets_are_consistent(name):
    mdp = envs.gridworld(name)
    preset = envs.PRESETS[name]
    assert mdp.name == name
    assert mdp.grid == list(preset.layout)
    assert mdp.shape == (mdp.nrow * mdp.ncol, 4)
    assert_array_equal(mdp.walls, mdp.chars == "#")
    assert_array_equal(mdp.terminal, mdp.walls | mdp.exits)
    assert not (mdp.initial[mdp.terminal] > 0).any()
    assert_allclose(mdp.P.sum(axis=2), 1.0)
    assert_allclose(mdp.R[mdp.P == 0], 0.0)
    # every move from a live cell pays the living reward unless it enters a special cell
    live = ~mdp.terminal & ~mdp.cliffs
    enters_special = mdp.exits | mdp.cliffs
    if mdp.cliffs.any():  # a step into the cliff lands on the start with the cliff's reward
        enters_special = enters_special | (mdp.initial > 0)
    plain = mdp.P[live][:, :, ~enters_special] > 0
    assert_allclose(mdp.R[live][:, :, ~enters_special][plain], mdp.living_reward)
    # noise: the intended direction has probability 1 - noise where nothing blocks it
    if mdp.noise == 0:
        assert set(np.unique(mdp.P)) == {0.0, 1.0}
    assert isinstance(mdp.with_gamma(0.5), envs.GridMDP)
    assert mdp.with_gamma(0.5).gamma == 0.5 and mdp.with_gamma(0.5).grid == mdp.grid


def test_explicit_arguments_beat_preset_defaults():
    assert envs.gridworld("maze").noise == 0.0
    assert envs.gridworld("maze", noise=0.2).noise == 0.2
    # an explicit value equal to the function's default still wins over the preset
    assert envs.gridworld("mouse").living_reward == -1.0
    assert envs.gridworld("mouse", living_reward=0.0).living_reward == 0.0
    assert envs.gridworld("mouse", gamma=0.9).gamma == 0.9
    assert envs.gridworld("worked", reward_mode="add").reward_mode == "add"
    mdp = envs.gridworld("book", rewards={"+": 5.0})
    assert_allclose(mdp.R[mdp.state(0, 2), RIGHT, mdp.state(0, 3)], 5.0)
    assert mdp.cell_rewards["-"] == -1.0  # the rest of the preset's legend is kept


def test_reward_modes():
    layout = ["S.G"]
    add = envs.gridworld(layout, noise=0.0, living_reward=-1.0, rewards={"G": 10.0})
    rep = envs.gridworld(layout, noise=0.0, living_reward=-1.0, rewards={"G": 10.0},
                         reward_mode="replace")
    assert_allclose(add.R[1, RIGHT, 2], 9.0)
    assert_allclose(rep.R[1, RIGHT, 2], 10.0)
    assert_allclose(add.R[0, RIGHT, 1], -1.0)
    assert_allclose(rep.R[0, RIGHT, 1], -1.0)


def test_text_layouts():
    text = """
        S..+
        .#.-
    """
    a = envs.gridworld(text)
    b = envs.gridworld(["S..+", ".#.-"])
    assert_same_mdp(a, b)
    assert a.grid == ["S..+", ".#.-"]
    assert a.name is None
    one_row = envs.gridworld("S..G", noise=0.0)
    assert one_row.shape == (4, 4)
    # without S the start is uniform over the free cells
    no_start = envs.gridworld(["..", ".G"])
    assert_allclose(no_start.initial, [1 / 3, 1 / 3, 1 / 3, 0.0])


def test_as_grid_and_arrows():
    mdp = envs.gridworld("book")
    V = np.arange(12, dtype=float)
    grid = envs.grid_values_to_array(mdp, V)
    assert grid.shape == (3, 4)
    assert np.isnan(grid[1, 1]) and np.isnan(grid).sum() == 1
    assert_allclose(grid[2, 0], 8.0)
    assert_allclose(mdp.as_grid(np.zeros(12), terminal_rewards=True)[[0, 1], [3, 3]], [1, -1])
    uniform = np.full((12, 4), 0.25)
    uniform[:, RIGHT] = 0.4
    uniform[:, [UP, DOWN, LEFT]] = 0.2
    assert mdp.policy_arrows(uniform, letters=True)[2] == "E E E E"
    with pytest.raises(ValueError, match="shape"):
        mdp.as_grid(np.zeros(11))


@st.composite
def layouts(draw):
    """Random small layouts with at least one free cell."""
    nrow = draw(st.integers(1, 4))
    ncol = draw(st.integers(1, 5))
    cells = draw(st.lists(st.sampled_from(".....#SGPX"), min_size=nrow * ncol,
                          max_size=nrow * ncol))
    if not set(cells) & {".", "S"}:
        cells[draw(st.integers(0, nrow * ncol - 1))] = "."
    return ["".join(cells[r * ncol:(r + 1) * ncol]) for r in range(nrow)]


@settings(max_examples=40, deadline=None)
@given(layout=layouts(), noise=st.sampled_from([0.0, 0.2, 1.0]),
       mode=st.sampled_from(["add", "replace"]))
def test_random_layouts(layout, noise, mode):
    mdp = envs.gridworld(layout, noise=noise, living_reward=-0.5, gamma=1.0, reward_mode=mode)
    assert mdp.grid == layout
    live = ~mdp.terminal
    # walls and cliffs are never entered; terminal cells (walls included) absorb
    assert_allclose(mdp.P[live][:, :, mdp.walls | mdp.cliffs], 0.0)
    for s in np.flatnonzero(mdp.terminal):
        assert_allclose(mdp.P[s, :, s], 1.0)
    assert_allclose(mdp.P.sum(axis=2), 1.0)
    if not mdp.cliffs.any():  # next cells: the intended one and/or the two slips
        most = {0.0: 1, 0.2: 3, 1.0: 2}[noise]
        assert (mdp.P > 0).sum(axis=2).max() <= most
    assert_same_mdp(from_gymnasium(envs.make_env(mdp), gamma=1.0), mdp)


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("bok",), {}, "unknown gridworld preset 'bok'"),
        ((["...", ".."],), {}, "ragged: row 1 has 2 characters, row 0 has 3"),
        ((["S.Z"],), {}, "unknown layout character 'Z' at row 0, column 2"),
        (("book",), {"noise": -0.1}, r"noise must lie in \[0, 1\]"),
        (("book",), {"noise": 1.5}, r"noise must lie in \[0, 1\]"),
        (("book",), {"noise": float("nan")}, r"noise must lie in \[0, 1\]"),
        (("book",), {"gamma": 1.5}, r"gamma must lie in \[0, 1\]"),
        (("book",), {"rewards": {"#": 1.0}}, "cannot be given a reward"),
        (("book",), {"rewards": {"GG": 1.0}}, "single characters"),
        (("book",), {"reward_mode": "sum"}, "reward_mode"),
        ((["#G"],), {}, "no free cell"),
        (([],), {}, "empty"),
    ],
)
def test_gridworld_bad_input(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        envs.gridworld(*args, **kwargs)


def test_env_bad_input():
    with pytest.raises(TypeError, match="MDP"):
        envs.TabularEnv("book")
    with pytest.raises(ValueError, match="render_mode"):
        envs.make_env(envs.little_mdp(), render_mode="human")
    env = envs.make_env(envs.little_mdp())
    with pytest.raises(gym.error.ResetNeeded):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)


# -- Gymnasium: registration, checker, round trips -----------------------------------------
@pytest.mark.parametrize("env_id", list(envs.ENV_IDS))
def test_registered_envs_pass_check_env(env_id):
    assert env_id in gym.registry
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    env.close()


@pytest.mark.parametrize("env_id", list(envs.ENV_IDS))
def test_registered_envs_round_trip(env_id):
    env = gym.make(env_id)
    mdp = env.unwrapped.mdp
    assert_same_mdp(from_gymnasium(env, gamma=mdp.gamma), mdp)
    assert env.spec.max_episode_steps == envs.ENV_IDS[env_id].get("max_episode_steps")


def test_registration_is_idempotent():
    import importlib

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.reload(envs)
    assert [str(w.message) for w in caught] == []
    assert gym.spec("rl101/LittleMDP-v0").max_episode_steps == 100


def test_gridworld_env_kwargs():
    env = gym.make("rl101/GridWorld-v0", layout=["S.G"], noise=0.0, living_reward=-1.0)
    assert env.unwrapped.mdp.shape == (3, 4)
    s, _ = env.reset(seed=0)
    assert s == 0
    env.step(RIGHT)
    s2, r, terminated, truncated, _ = env.step(RIGHT)
    assert (s2, r, terminated, truncated) == (2, 0.0, True, False)  # -1 + 1 ("add")


@pytest.mark.parametrize(
    "mdp", [envs.little_mdp(), envs.dice21(), envs.gridworld("book"), envs.gridworld("cliff")],
    ids=["little", "dice21", "book", "cliff"],
)
def test_make_env_round_trip(mdp):
    env = envs.make_env(mdp)
    assert isinstance(env, gym.Env)
    assert env.observation_space == gym.spaces.Discrete(mdp.n_states)
    assert env.action_space == gym.spaces.Discrete(mdp.n_actions)
    assert_same_mdp(from_gymnasium(env, gamma=mdp.gamma), mdp)
    # the table has gymnasium's format
    for s in range(mdp.n_states):
        for a in range(mdp.n_actions):
            outcomes = env.P[s][a]
            assert_allclose(sum(p for p, *_ in outcomes), 1.0)
            for p, s2, r, done in outcomes:
                assert type(s2) is int and type(r) is float and type(done) is bool
                assert done == bool(mdp.terminal[s2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_mdps_round_trip(seed):
    rng = np.random.default_rng(seed)
    dense = random_mdp(6, 3, rng, n_terminal=2)
    assert_same_mdp(from_gymnasium(envs.make_env(dense), gamma=0.9), dense)
    sparse = random_mdp(30, 2, rng, n_successors=3, n_terminal=1, sparse=True)
    back = from_gymnasium(envs.make_env(sparse), gamma=0.9)
    assert_allclose(back.P, sparse.dense_P(), atol=1e-12)
    assert_allclose(back.r, sparse.r, atol=1e-12)


@pytest.mark.parametrize("slippery", [True, False])
def test_frozen_lake_converts(slippery):
    env = gym.make("FrozenLake-v1", is_slippery=slippery)
    mdp = from_gymnasium(env, gamma=0.99)
    assert mdp.shape == (16, 4)
    assert_allclose(mdp.P.sum(axis=2), 1.0)
    desc = env.unwrapped.desc.astype(str).ravel()
    assert_array_equal(mdp.terminal, np.isin(desc, ["H", "G"]))
    assert_allclose(mdp.initial, desc == "S")
    if not slippery:
        assert set(np.unique(mdp.P)) == {0.0, 1.0}
    else:  # FrozenLake's own action order is LEFT, DOWN, RIGHT, UP
        assert_allclose(mdp.P[0, 0, [0, 4]], [2 / 3, 1 / 3])
    assert_allclose(mdp.r[14, 2], 1 / 3 if slippery else 1.0)  # into the goal


def test_cliff_walking_and_taxi_convert():
    cliff = from_gymnasium(gym.make(latest_id("CliffWalking")), gamma=1.0)
    assert cliff.shape == (48, 4)
    assert_array_equal(np.flatnonzero(cliff.terminal), [47])
    assert_allclose(cliff.P.sum(axis=2), 1.0)

    taxi_env = gym.make(latest_id("Taxi"))
    taxi = from_gymnasium(taxi_env, gamma=0.99)
    assert taxi.shape == (500, 6)
    assert_allclose(taxi.P.sum(axis=2), 1.0)
    locs = taxi_env.unwrapped.locs
    terminals = np.flatnonzero(taxi.terminal)
    assert len(terminals) == 4  # passenger delivered, one per destination
    for s in terminals:
        row, col, passenger, destination = taxi_env.unwrapped.decode(int(s))
        assert passenger == destination and (row, col) == tuple(locs[destination])
    assert_allclose(taxi.initial.sum(), 1.0)


def test_gymnasium_1_4_ids():
    """The ids DESIGN.md relies on (Gymnasium 1.4: Taxi-v4, CliffWalking-v1)."""
    assert "FrozenLake-v1" in gym.registry
    assert latest_id("Taxi") in gym.registry
    assert latest_id("CliffWalking") in gym.registry


# -- sampling ------------------------------------------------------------------------------
def test_seeded_step_statistics_book_grid():
    env = gym.make("rl101/BookGrid-v0")
    mdp = env.unwrapped.mdp
    start = mdp.state_xy(1, 1, base=1)
    n = 5000
    env.reset(seed=12345)
    counts = np.zeros(mdp.n_states)
    for _ in range(n):
        s, _ = env.reset()
        assert s == start
        s2, *_ = env.step(UP)
        counts[s2] += 1
    cells = [mdp.state_xy(1, 2, base=1), mdp.state_xy(2, 1, base=1), start]
    p = np.array([0.8, 0.1, 0.1])
    assert counts[cells].sum() == n
    sigma = np.sqrt(n * p * (1 - p))
    assert np.all(np.abs(counts[cells] - n * p) < 3 * sigma), counts[cells]


def test_reset_samples_the_initial_distribution():
    env = envs.make_env(envs.gridworld("maze"))
    mdp = env.mdp
    env.reset(seed=7)
    n = 4600
    counts = np.bincount([env.reset()[0] for _ in range(n)], minlength=mdp.n_states)
    live = mdp.initial > 0
    assert counts[~live].sum() == 0
    chi2 = ((counts[live] - n * mdp.initial[live]) ** 2 / (n * mdp.initial[live])).sum()
    assert chi2 < stats.chi2.ppf(0.999, live.sum() - 1)


def test_seeding_is_reproducible_and_uses_no_globals():
    np.random.seed(0)
    random.seed(0)
    np_state, py_state = np.random.get_state(), random.getstate()

    def trajectory(seed):
        env = gym.make("rl101/Dice21-v0")
        s, _ = env.reset(seed=seed)
        out = [s]
        done = False
        while not done:
            s, r, terminated, truncated, _ = env.step(envs.ROLL if s < 16 else envs.STOP)
            out += [s, r]
            done = terminated or truncated
        return out

    assert trajectory(3) == trajectory(3)
    assert len({tuple(trajectory(seed)) for seed in range(20)}) > 1
    after_np, after_py = np.random.get_state(), random.getstate()
    assert after_np[0] == np_state[0] and np.array_equal(after_np[1], np_state[1])
    assert after_py == py_state


def test_terminal_state_stays_put():
    env = envs.make_env(envs.gridworld(["SG"], noise=0.0))
    env.reset(seed=0)
    assert env.step(RIGHT)[:3] == (1, 1.0, True)
    assert env.step(LEFT)[:3] == (1, 0.0, True)


def test_little_mdp_truncates_after_100_steps():
    env = gym.make("rl101/LittleMDP-v0")
    env.reset(seed=0)
    for t in range(100):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
    assert truncated and t == 99


# -- rendering -----------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", list(envs.ENV_IDS))
def test_rendering(env_id):
    env = gym.make(env_id, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert isinstance(text, str) and text
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert isinstance(img, np.ndarray) and img.dtype == np.uint8
    assert img.ndim == 3 and img.shape[2] == 3


def test_grid_rendering_shows_the_agent():
    env = envs.make_env(envs.gridworld("book"), render_mode="ansi")
    env.reset(seed=0)
    env.step(RIGHT)
    text = env.render()
    rows = text.splitlines()
    assert rows[0] == ". . . +" and rows[1] == ". # . -"
    assert rows[2].count("@") == 1
    assert "East" in rows[3]
    env.render_mode = "rgb_array"
    img = env.render()
    assert img.shape == (3 * 16, 4 * 16, 3)
    r, c = env.mdp.cell(env.s)
    assert tuple(img[r * 16 + 8, c * 16 + 8]) == (30, 90, 220)  # the agent
    assert tuple(img[1 * 16 + 8, 1 * 16 + 8]) == (60, 60, 60)  # the wall


def test_render_without_mode_warns():
    env = envs.make_env(envs.little_mdp())
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


# -- the SCOOL deck's perceptual maze and its variants ---------------------------------------
def test_perceptual_maze_passes_check_env():
    for env_id in envs.PARTIAL_ENV_IDS:
        env = gym.make(env_id)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert [str(w.message) for w in caught] == []
        assert env.spec.max_episode_steps == 5000
    for kwargs in ({"perception": "cells"}, {"variant": "wall_blocks"},
                   {"variant": "goal_farther", "render_mode": "ansi"}):
        env = gym.make("rl101/PerceptualMaze-v0", **kwargs).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        assert [str(w.message) for w in caught] == []


def test_perceptual_maze_observations():
    """Observation = 4-bit code of the blocked neighbours, bit d for direction d (N, E, S, W);
    the position itself is hidden (empty info)."""
    env = envs.PerceptualMazeEnv()
    mdp = env.grid_mdp
    assert env.observation_space == gym.spaces.Discrete(16)
    assert mdp.grid == list(envs.PRESETS["maze"].layout)
    # top-left corner: North and West blocked = 1 + 8; (1, 1): East is the wall at (1, 2)
    assert env.observe(mdp.state(0, 0)) == 1 + 8
    assert env.observe(mdp.state(1, 1)) == 2
    assert env.observe(mdp.state(3, 4)) == 0  # in the open
    assert env.observe(mdp.state(1, 8)) == 2 + 8  # the grid's edge East, a wall West
    assert env.observe(mdp.state(0, 6)) == 1 + 2  # edge to the North, wall to the East
    s, info = env.reset(seed=0)
    assert info == {} and s == env.observe(env.position)
    # walking into the goal pays 100 and ends the episode; every other step pays 0
    env.position = mdp.state(1, 8)
    obs, r, terminated, truncated, info = env.step(UP)
    assert (r, terminated, truncated, info) == (100.0, True, False, {})
    env.position = mdp.state(3, 4)
    assert env.step(RIGHT)[1:3] == (0.0, False)
    assert env.position == mdp.state(3, 5)
    env.position = mdp.state(0, 0)
    assert env.step(UP)[0] == 1 + 8 and env.position == mdp.state(0, 0)  # bumped
    # "cells": free 0, blocked 1, goal 2 in base 3; the goal is visible next to it
    cells = envs.PerceptualMazeEnv(perception="cells")
    assert cells.observation_space == gym.spaces.Discrete(81)
    # (1, 8): the goal North (2), the edge East (1), free South (0), a wall West (1)
    assert cells.observe(mdp.state(1, 8)) == 2 * 1 + 1 * 3 + 0 * 9 + 1 * 27
    # starts are uniform over the free cells, never the goal or a wall
    starts = set()
    for _ in range(600):
        env.reset()
        starts.add(env.position)
    assert starts == set(np.flatnonzero(~mdp.terminal))
    with pytest.raises(gym.error.ResetNeeded):
        envs.PerceptualMazeEnv().step(0)


def test_maze_variants():
    original = envs.maze_mdp()
    assert_same_mdp(original, envs.gridworld("maze"))
    for name, spec in envs.MAZE_VARIANTS.items():
        mdp = envs.maze_mdp(name)
        assert mdp.shape == (54, 4)
        (goal,) = np.flatnonzero(mdp.exits)
        assert mdp.cell(goal) == spec["goal"]
        for cell in spec["walls"]:
            assert mdp.walls[mdp.state(*cell)]
        V = value_iteration(mdp)[0]
        live = ~mdp.terminal
        assert np.all(V[live] > 0)  # the goal stays reachable from every free cell
    # the blocking wall lengthens the way to the goal from (3, 5): 6 steps become 10 (via
    # row 5); the reward 100 comes with the last step, so V = 100 gamma^(steps - 1)
    V0, V1 = value_iteration(original)[0], value_iteration(envs.maze_mdp("wall_blocks"))[0]
    s = original.state(3, 5)
    assert_allclose([V0[s], V1[s]], [100 * 0.9**5, 100 * 0.9**9])
    assert envs.maze_layout(layout=["..G", ".#."], goal=(1, 0), walls=[(0, 1)]) == [
        ".#.", "G#."]


def test_maze_schedule_switches_at_the_given_episode():
    schedule = envs.maze_schedule("goal_nearby", 60)
    assert schedule(0) is schedule(59)
    assert schedule(60) is schedule(1000) and schedule(60) is not schedule(0)
    assert schedule(0).unwrapped.variant == "original"
    assert schedule(60).unwrapped.variant == "goal_nearby"
    assert isinstance(schedule(0), gym.wrappers.TimeLimit)
    position = envs.maze_schedule("wall_blocks", 180, observation="position")
    assert position(200).observation_space == gym.spaces.Discrete(54)
    assert position(200).unwrapped.mdp.walls[position(200).unwrapped.mdp.state(3, 7)]
    assert "EnvSchedule" in repr(position)
    position.close()


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: envs.maze_mdp("goal_moves"), "unknown maze variant"),
        (lambda: envs.maze_schedule("goal_nearby", 0), "switch_episode"),
        (lambda: envs.maze_schedule("goal_nearby", 5, observation="full"), "observation"),
        (lambda: envs.maze_layout(goal=(0, 7)), "on a wall"),
        (lambda: envs.maze_layout(goal=(9, 9)), "outside"),
        (lambda: envs.maze_layout(walls=[(0, 8)]), "on the goal"),
        (lambda: envs.maze_layout("wall_blocks", layout=[".G"]), "custom layout"),
        (lambda: envs.maze_layout(layout=["..", ".."]), "exactly one goal"),
        (lambda: envs.PerceptualMazeEnv(perception="smell"), "perception"),
        (lambda: envs.PerceptualMazeEnv(render_mode="human"), "render_mode"),
        (lambda: envs.EnvSchedule({}), "non-empty"),
        (lambda: envs.EnvSchedule({5: envs.PerceptualMazeEnv()}), "episode 0"),
    ],
)
def test_maze_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_perceptual_maze_renders():
    env = gym.make("rl101/PerceptualMaze-v0", render_mode="ansi")
    env.reset(seed=1)
    env.step(RIGHT)
    text = env.render()
    assert text.count("@") == 1 and "sees" in text and "East" in text
    env = gym.make("rl101/PerceptualMaze-v0", render_mode="rgb_array")
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (6 * 16, 9 * 16, 3) and img.dtype == np.uint8
