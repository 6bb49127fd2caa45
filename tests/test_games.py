"""Chapter 11's games: rules, canonical form, symmetries, the exact solvers, the opponents and
the Gymnasium env (rl101.envs.games)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rl101.envs import games

TTT, C4 = games.TicTacToe(), games.ConnectFour()


def _play(game, moves, state=None):
    state = game.initial() if state is None else state
    for a in moves:
        state = game.play(state, a)
    return state


_random_positions = games.random_positions


# -- rules ------------------------------------------------------------------------------------
def test_tictactoe_rules_and_terminal_value_from_the_movers_view():
    s = _play(TTT, [0, 3, 1, 4])          # X: 0 1, O: 3 4; X to move
    assert TTT.to_move(s) == 0 and TTT.terminal_value(s) is None
    assert TTT.legal_moves(s) == [2, 5, 6, 7, 8]
    won = TTT.play(s, 2)                  # X completes the top row; O is to move and has lost
    assert TTT.terminal_value(won) == -1.0
    assert not TTT.legal_mask(won).any()
    np.testing.assert_array_equal(TTT.board(won), [[1, 1, 1], [-1, -1, 0], [0, 0, 0]])
    np.testing.assert_array_equal(TTT.canonical(won), -TTT.board(won))  # O's point of view
    draw = _play(TTT, [0, 1, 2, 4, 3, 5, 7, 6, 8])
    assert TTT.terminal_value(draw) == 0.0
    with pytest.raises(ValueError, match="not legal"):
        TTT.play(s, 0)
    assert TTT.from_board(TTT.board(s)) == s


def test_connect4_rules_gravity_and_lines():
    s = _play(C4, [3, 3, 3, 3, 3, 3])     # column 3 full
    assert 3 not in C4.legal_moves(s)
    b = C4.board(s)
    np.testing.assert_array_equal(b[:, 3], [-1, 1, -1, 1, -1, 1])  # bottom row last
    with pytest.raises(ValueError, match="not legal"):
        C4.play(s, 3)
    # horizontal, vertical and both diagonals
    assert C4.terminal_value(_play(C4, [0, 0, 1, 1, 2, 2, 3])) == -1.0
    assert C4.terminal_value(_play(C4, [0, 1, 0, 1, 0, 1, 0])) == -1.0
    diag = [0, 1, 1, 2, 2, 3, 2, 3, 3, 5, 3]      # X on (0,0) (1,1) (2,2) (3,3)
    assert C4.terminal_value(_play(C4, diag)) == -1.0
    anti = [6, 5, 5, 4, 4, 3, 4, 3, 3, 1, 3]
    assert C4.terminal_value(_play(C4, anti)) == -1.0
    # three in a row plus a wrap-around across columns is no line
    assert C4.terminal_value(_play(C4, [0, 6, 0, 6, 0, 1])) is None
    assert C4.from_board(C4.board(s)) == s


@pytest.mark.parametrize("game", [TTT, C4], ids=["tictactoe", "connect4"])
def test_batched_rules_agree_with_the_scalar_ones(game):
    rng = np.random.default_rng(1)
    states = _random_positions(game, 60, rng)
    arr = np.array(states, dtype=np.int64)
    np.testing.assert_array_equal(game.legal_batch(arr),
                                  np.array([game.legal_mask(s) for s in states]))
    np.testing.assert_array_equal(game.encode_batch(arr),
                                  np.array([game.encode(s).ravel() for s in states]))
    moves = np.array([game.legal_moves(s)[rng.integers(len(game.legal_moves(s)))]
                      for s in states])
    nxt = game.play_batch(arr, moves)
    assert [tuple(map(int, r)) for r in nxt] == [game.play(s, a) for s, a in zip(states, moves)]
    done, value = game.terminal_batch(nxt)
    ref = [game.terminal_value(game.play(s, a)) for s, a in zip(states, moves)]
    np.testing.assert_array_equal(done, [r is not None for r in ref])
    np.testing.assert_array_equal(value, [0.0 if r is None else r for r in ref])


# -- symmetries ---------------------------------------------------------------------------------
def test_tictactoe_symmetries_are_the_eight_of_the_square():
    s = _play(TTT, [0, 5])                 # X in a corner, O on an edge: no symmetry fixes it
    pi = np.arange(9.0)
    syms = TTT.symmetries(s, pi)
    assert len(syms) == 8 and syms[0][0] == s
    np.testing.assert_array_equal(syms[0][1], pi)
    assert len({st for st, _ in syms}) == 8
    for st, p in syms:
        # the policy moves with the board: the prior of each stone's cell follows the stone
        b0, b1 = TTT.canonical(s).ravel(), TTT.canonical(st).ravel()
        for cell in np.flatnonzero(b1):
            src = int(p[cell])             # pi = arange: p[cell] names the source cell
            assert b0[src] == b1[cell]
    # values are invariant under symmetry (the solver's table agrees)
    values = games.solve_tictactoe()
    for st in _random_positions(TTT, 30, np.random.default_rng(2)):
        assert {values[x] for x, _ in TTT.symmetries(st)} == {values[st]}


def test_connect4_mirror():
    s = _play(C4, [0, 1, 1])
    (ident, p0), (mirror, p1) = C4.symmetries(s, np.arange(7.0))
    assert ident == s
    np.testing.assert_array_equal(C4.board(mirror), C4.board(s)[:, ::-1])
    np.testing.assert_array_equal(p1, np.arange(7.0)[::-1])
    assert mirror == _play(C4, [6, 5, 5])


# -- exact solvers ------------------------------------------------------------------------------
def test_tictactoe_has_5478_positions_and_perfect_play_draws():
    values = games.solve_tictactoe()
    assert len(values) == 5478
    assert values[TTT.initial()] == 0.0
    assert set(values.values()) == {-1.0, 0.0, 1.0}
    assert games.perfect_moves(TTT, TTT.initial()) == list(range(9))  # all draw
    # X in the centre: O must take a corner (an edge loses)
    assert games.perfect_moves(TTT, _play(TTT, [4])) == [0, 2, 6, 8]
    # X to move with two in a row: win at once; O to move must block
    assert games.perfect_moves(TTT, _play(TTT, [0, 3, 1, 4])) == [2]
    assert games.perfect_moves(TTT, _play(TTT, [0, 4, 1])) == [2]
    rng = np.random.default_rng(0)
    assert games.perfect_move(TTT, _play(TTT, [4]), rng) in (0, 2, 6, 8)
    with pytest.raises(ValueError, match="tic-tac-toe only"):
        games.perfect_move(C4, C4.initial())
    with pytest.raises(ValueError, match="over"):
        games.perfect_move(TTT, _play(TTT, [0, 3, 1, 4, 2]))


def test_perfect_players_always_draw_and_beat_random_often():
    rng = np.random.default_rng(3)
    perfect, rand = games.PerfectPlayer(), games.RandomPlayer()
    assert all(games.play_match(TTT, perfect, perfect, rng) == 0 for _ in range(20))
    results = [games.play_match(TTT, perfect, rand, rng) for _ in range(100)]
    assert min(results) >= 0 and np.mean(results) > 0.8


def test_connect4_solver_agrees_with_full_minimax_on_late_positions():
    """Alpha-beta with a transposition table equals plain negamax to the end."""
    rng = np.random.default_rng(4)
    table = {}
    for s in _random_positions(C4, 12, rng, min_stones=33, max_stones=36):
        empty = 42 - C4.n_stones(s)
        exact = games.minimax_values(C4, s, empty)   # full-depth negamax, no pruning
        got = games.connect4_move_values(s, table=table)
        for a, v in got.items():
            assert v == exact[a], (C4.render(s), a, v, exact[a])
        assert games.solve_connect4(s) == exact.max()


def test_connect4_solver_known_positions():
    # X has three in the bottom row with both ends open: a win for X at once
    s = _play(C4, [2, 2, 3, 3, 4, 4])
    assert games.solve_connect4(s) == 1
    vals = games.connect4_move_values(s)
    assert vals[1] == 1 and vals[5] == 1
    # O to move after X's three: O cannot block both ends, O loses
    s2 = _play(C4, [2, 6, 3, 6, 4])
    assert games.solve_connect4(s2) == -1


def test_minimax_players():
    rng = np.random.default_rng(5)
    s = _play(C4, [2, 2, 3, 3])           # X to move: 4 or 1 threatens, no win yet
    q1 = games.minimax_values(C4, _play(C4, [2, 2, 3, 3, 4, 4]), 1)
    assert q1[1] == 1 and q1[5] == 1 and q1[0] == 0
    # depth 2 blocks an immediate threat: O to move must play 1 or 5... (both ends: lost)
    q2 = games.minimax_values(C4, _play(C4, [0, 6, 0, 6, 0]), 2)   # X has 3 in column 0
    assert np.argmax(q2) == 0 and q2[0] == 0 and all(q2[a] == -1 for a in range(1, 6))
    assert games.MinimaxPlayer(2)(C4, _play(C4, [0, 6, 0, 6, 0]), rng) == 0
    assert games.MinimaxPlayer(1)(C4, s, rng) in C4.legal_moves(s)
    # depth-2 minimax never loses to random play in a few games, as first player
    wins = [games.play_match(C4, games.MinimaxPlayer(2), games.RandomPlayer(), rng)
            for _ in range(6)]
    assert np.mean(wins) > 0.5
    with pytest.raises(ValueError):
        games.minimax_values(C4, s, 0)


# -- the Gymnasium env -------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", list(games.GAME_ENV_IDS))
def test_game_envs_pass_check_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_env_against_the_perfect_player_never_wins():
    env = games.GameEnv("tictactoe", opponent=games.PerfectPlayer(), agent_first=None)
    rng = np.random.default_rng(6)
    returns = []
    for ep in range(20):
        obs, info = env.reset(seed=ep)
        done = False
        while not done:
            a = int(rng.choice(np.flatnonzero(info["action_mask"])))
            obs, r, done, trunc, info = env.step(a)
            assert obs.shape == (3, 3) and not trunc
        returns.append(r)
    assert max(returns) <= 0 and min(returns) == -1
    # an illegal move loses at once
    obs, info = env.reset(seed=0)
    occupied = int(np.flatnonzero(info["action_mask"] == 0)[0]) if not info[
        "action_mask"].all() else None
    if occupied is not None:
        _, r, done, _, info = env.step(occupied)
        assert r == -1.0 and done and info["illegal"]
