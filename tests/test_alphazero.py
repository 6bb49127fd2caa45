"""Chapter 11: PUCT, the negamax backup, the visit-count policy, the two searches, the AlphaZero
loss and self-play targets (rl101.alphazero). Small seeded budgets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rl101 import alphazero as az
from rl101.envs import games

TTT, C4 = games.TicTacToe(), games.ConnectFour()


def _play(game, moves):
    s = game.initial()
    for a in moves:
        s = game.play(s, a)
    return s


# -- PUCT ---------------------------------------------------------------------------------------
def test_puct_scores_the_decks_formula():
    Q, N, P = [0.5, 0.0, 0.0], [2, 1, 0], [0.2, 0.3, 0.5]
    got = az.puct_scores(Q, N, P, 1.0)
    r3 = np.sqrt(3.0)
    np.testing.assert_allclose(got, [0.5 + 0.2 * r3 / 3, 0.3 * r3 / 2, 0.5 * r3], rtol=1e-12)
    np.testing.assert_allclose(got, [0.6155, 0.2598, 0.8660], atol=5e-5)
    masked = az.puct_scores(Q, N, P, 1.0, legal=[True, True, False])
    assert masked[2] == -np.inf and az.select_action(Q, N, P, 1.0, [True, True, False]) == 0
    # batched over nodes: rows are independent
    batch = az.puct_scores(np.array([Q, Q]), np.array([N, [0, 0, 0]]), np.array([P, P]), 1.0)
    np.testing.assert_allclose(batch[1], Q)
    with pytest.raises(ValueError, match="same shape"):
        az.puct_scores([0.0], [1, 2], [0.5, 0.5], 1.0)
    with pytest.raises(ValueError, match="no legal move"):
        az.select_action([0, 0], [0, 0], [0.5, 0.5], 1.0, [False, False])


def test_puct_rule_at_an_unvisited_node_and_unvisited_children_first():
    # a node never visited: the exploration term is 0, the prior decides
    assert az.select_action([0, 0, 0], [0, 0, 0], [0.2, 0.5, 0.3], 1.0) == 1
    assert az.select_action([0, 0, 0], [0, 0, 0], [0.2, 0.5, 0.3], 1.0,
                            [True, False, True]) == 2
    # equal priors, visited children no better than 0: an unvisited child is picked first
    rng = np.random.default_rng(0)
    for _ in range(200):
        A = int(rng.integers(2, 8))
        N = rng.integers(0, 20, size=A).astype(float)
        i, j = rng.choice(A, size=2, replace=False)
        N[i], N[j] = 0, max(N.max(), 1)
        Q = np.where(N > 0, -rng.random(A), 0.0)
        P = np.full(A, 1.0 / A)
        a = az.select_action(Q, N, P, float(rng.uniform(0.1, 3)))
        assert N[a] == 0
    # the exploration bonus grows like sqrt(total) and shrinks like 1 / (1 + N)
    s1 = az.puct_scores([0, 0], [3, 1], [0.5, 0.5], 2.0)
    s2 = az.puct_scores([0, 0], [15, 1], [0.5, 0.5], 2.0)
    np.testing.assert_allclose(s2[1] / s1[1], 2.0)
    np.testing.assert_allclose(s1[1] / s1[0], 2.0)


# -- backup -------------------------------------------------------------------------------------
def test_backup_alternates_signs_and_equals_the_running_mean():
    N, W = np.zeros((3, 2)), np.zeros((3, 2))
    path = [(0, 1), (1, 0), (2, 1)]           # root -> node 1 -> node 2 -> leaf
    az.backup(N, W, path, 1.0)                # the leaf's mover has won
    np.testing.assert_array_equal(N, [[0, 1], [1, 0], [0, 1]])
    # the last edge is the opponent's: -1; then +1 at node 1; -1 at the root
    np.testing.assert_array_equal(W, [[0, -1], [1, 0], [0, -1]])
    rng = np.random.default_rng(1)
    values = rng.uniform(-1, 1, size=25)
    N, W = np.zeros((2, 3)), np.zeros((2, 3))
    Q = 0.0
    for k, v in enumerate(values, start=1):
        az.backup(N, W, [(0, 2), (1, 0)], v)
        Q += (v - Q) / k                       # the deck's running mean at node 1
    np.testing.assert_allclose(W[1, 0] / N[1, 0], -Q)
    np.testing.assert_allclose(W[0, 2] / N[0, 2], Q)


# -- the visit-count policy ----------------------------------------------------------------------
def test_visit_policy_temperature():
    N = np.array([10.0, 30.0, 30.0, 0.0])
    np.testing.assert_allclose(az.visit_policy(N, 1.0), N / N.sum())
    np.testing.assert_allclose(az.visit_policy(N, 0.5), N ** 2 / (N ** 2).sum())
    np.testing.assert_allclose(az.visit_policy(N, 0.0), [0, 0.5, 0.5, 0])
    np.testing.assert_allclose(az.visit_policy(N, 1e-3), [0, 0.5, 0.5, 0], atol=1e-12)
    big = np.array([1e6, 2e6, 3e6])
    pi = az.visit_policy(big, 0.01)
    assert np.isfinite(pi).all()
    np.testing.assert_allclose(pi, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(az.visit_policy(np.array([[1.0, 3.0], [2.0, 2.0]]), 1.0),
                               [[0.25, 0.75], [0.5, 0.5]])
    for bad in ([1.0, -1.0], [0.0, 0.0]):
        with pytest.raises(ValueError):
            az.visit_policy(bad, 1.0)
    with pytest.raises(ValueError, match="temperature"):
        az.visit_policy(N, -1.0)


def test_dirichlet_noise_stays_on_legal_moves_and_sums_to_one():
    rng = np.random.default_rng(2)
    P = np.array([[0.5, 0.5, 0.0, 0.0]] * 2000)
    legal = np.array([True, True, True, False])
    out = az.dirichlet_noise(P, np.broadcast_to(legal, P.shape), 0.3, 0.25, rng)
    np.testing.assert_allclose(out.sum(1), 1.0)
    assert (out[:, 3] == 0).all() and (out >= 0).all()
    # the noise's mean is uniform over the legal moves: E = 0.75 P + 0.25 / 3
    np.testing.assert_allclose(out.mean(0), [0.375 + 0.25 / 3, 0.375 + 0.25 / 3, 0.25 / 3, 0],
                               atol=0.01)


# -- the searches ------------------------------------------------------------------------------
POSITIONS = {
    "X wins in 2": ([0, 3, 1, 4], 2),   # X to move, 0 1 in the top row
    "O must block": ([0, 4, 1], 2),
    "X must block the column": ([4, 0, 8, 3], 6),
}


@pytest.mark.parametrize("label", list(POSITIONS))
def test_both_searches_find_wins_and_blocks(label):
    moves, best = POSITIONS[label]
    s = _play(TTT, moves)
    N1 = az.mcts_python(TTT, s, n_simulations=300, c_puct=1.5)
    N2, _ = az.mcts_search(TTT, s, n_simulations=300, evaluate=az.uniform_evaluator(TTT))
    np.testing.assert_array_equal(N1, N2)     # the same rules give the same visits
    assert N1.sum() == 300 and np.argmax(N1) == best
    Nr = az.mcts_python(TTT, s, n_simulations=300, rng=np.random.default_rng(0), rollout=True)
    assert Nr.sum() == 300 and np.argmax(Nr) == best
    assert (N1[np.flatnonzero(~TTT.legal_mask(s))] == 0).all()


def test_batched_search_equals_one_search_per_root():
    rng = np.random.default_rng(3)
    roots = []
    while len(roots) < 12:
        s = TTT.initial()
        for _ in range(int(rng.integers(0, 6))):
            m = TTT.legal_moves(s)
            s = TTT.play(s, m[rng.integers(len(m))])
        if not TTT.is_terminal(s):
            roots.append(s)
    ev = az.uniform_evaluator(TTT)
    Nb, Qb = az.BatchMCTS(TTT, ev).search(np.array(roots), 80)
    for i, s in enumerate(roots):
        N1, Q1 = az.mcts_python(TTT, s, n_simulations=80, return_q=True)
        np.testing.assert_array_equal(Nb[i], N1)
        np.testing.assert_allclose(Qb[i], Q1, atol=1e-12)
    assert (Nb.sum(1) == 80).all()
    # Connect-4 too, with rollouts: visits sum to the budget, legal moves only
    s = _play(C4, [3, 3, 3, 3, 3, 3])
    N, _ = az.mcts_search(C4, s, n_simulations=60, evaluate=az.rollout_evaluator(C4, rng))
    assert N.sum() == 60 and N[3] == 0
    with pytest.raises(ValueError, match="finished"):
        az.mcts_search(TTT, _play(TTT, [0, 3, 1, 4, 2]), n_simulations=5,
                       evaluate=az.uniform_evaluator(TTT))


def test_rollout_search_is_deterministic_from_rng_and_never_loses_to_random():
    s = _play(TTT, [4])
    a = az.mcts_python(TTT, s, n_simulations=50, rng=np.random.default_rng(7), rollout=True)
    b = az.mcts_python(TTT, s, n_simulations=50, rng=np.random.default_rng(7), rollout=True)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(8)
    def player(game, state, rng):
        return int(np.argmax(az.mcts_python(game, state, n_simulations=200, rng=rng,
                                            rollout=True)))

    w, d, lo = az.match(TTT, player, games.RandomPlayer(), n_games=10, rng=rng)
    assert lo == 0 and w >= 6


# -- the loss ----------------------------------------------------------------------------------
def test_alphazero_loss_value_and_gradient():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(5, 4, generator=g, dtype=torch.float64, requires_grad=True)
    v = torch.tanh(torch.randn(5, generator=g, dtype=torch.float64)).requires_grad_()
    pi = torch.softmax(torch.randn(5, 4, generator=g, dtype=torch.float64), 1)
    z = torch.tensor([1.0, -1.0, 0.0, 1.0, -1.0], dtype=torch.float64)
    theta = [torch.randn(3, generator=g, dtype=torch.float64, requires_grad=True)]
    loss = az.alphazero_loss(logits, v, pi, z, params=theta, c=0.1)
    p = torch.softmax(logits, 1)
    ref = ((z - v) ** 2).mean() - (pi * torch.log(p)).sum(1).mean() + 0.1 * (theta[0] ** 2).sum()
    np.testing.assert_allclose(loss.item(), ref.item(), rtol=1e-12)
    loss.backward()
    # analytic gradients: d/dlogits = (p - pi) / B, d/dv = -2 (z - v) / B, d/dtheta = 2 c theta
    np.testing.assert_allclose(logits.grad.numpy(), ((p - pi) / 5).detach().numpy(), atol=1e-12)
    np.testing.assert_allclose(v.grad.numpy(), (-2 * (z - v) / 5).detach().numpy(), atol=1e-12)
    np.testing.assert_allclose(theta[0].grad.numpy(), (0.2 * theta[0]).detach().numpy())
    # illegal moves: p restricted to the legal ones, no nan
    legal = torch.tensor([[True, True, False, True]] * 5)
    pi2 = pi * legal
    pi2 = pi2 / pi2.sum(1, keepdim=True)
    masked = az.alphazero_loss(logits, v, pi2, z, legal=legal)
    p2 = torch.softmax(logits[:, [0, 1, 3]], 1)
    ref2 = ((z - v) ** 2).mean() - (pi2[:, [0, 1, 3]] * torch.log(p2)).sum(1).mean()
    np.testing.assert_allclose(masked.item(), ref2.item(), rtol=1e-12)
    # the cross-entropy is pi^T log p, not p^T log pi: a reversed one differs
    terms = az.loss_terms(logits, v, pi, z)
    assert terms["l2"].item() == 0 and abs(terms["loss"].item() - (
        terms["value"] + terms["policy"]).item()) < 1e-12


# -- self-play and training ----------------------------------------------------------------------
def test_self_play_targets_from_each_movers_point_of_view():
    rng = np.random.default_rng(9)
    data = az.self_play(TTT, az.uniform_evaluator(TTT), n_games=8, n_simulations=20, rng=rng)
    assert len(data.z) == data.lengths.sum()
    np.testing.assert_allclose(data.pi.sum(1), 1.0)
    start = 0
    for g, n in enumerate(data.lengths):
        movers = [TTT.to_move((int(s[0]), int(s[1]))) for s in data.states[start:start + n]]
        assert movers == [k % 2 for k in range(n)]
        expected = [data.outcomes[g] if m == 0 else -data.outcomes[g] for m in movers]
        np.testing.assert_array_equal(data.z[start:start + n], expected)
        start += n
    assert (data.outcomes != 0).any() and set(np.unique(data.z)) <= {-1.0, 0.0, 1.0}


def test_train_runs_and_is_seeded():
    kw = dict(n_iterations=2, games_per_iteration=4, n_simulations=8, hidden=16,
              batch_size=32)
    a = az.train("tictactoe", rng=np.random.default_rng(0), **kw)
    b = az.train("tictactoe", rng=np.random.default_rng(0), **kw)
    assert len(a.history) == 2 and a.history["games"][-1] == 8
    for pa, pb in zip(a.net.parameters(), b.net.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    s = _play(TTT, [0, 4])
    assert a.act(s) in TTT.legal_moves(s)
    assert a.act(TTT.canonical(s)) == a.act(s)
    np.testing.assert_allclose(a.policy(s).sum(), 1.0)
    assert a.search_move(s, 10) in TTT.legal_moves(s)


def test_versus_perfect_counts_every_tie_break():
    perfect = lambda game, state, rng: games.perfect_move(game, state)  # noqa: E731
    out = az.versus_perfect(perfect)
    assert out["first"][0] == out["first"][2] == 0 and out["first"][1] > 1
    assert out["second"][2] == 0 and out["second"][1] > 9
    first_free = lambda game, state, rng: game.legal_moves(state)[0]  # noqa: E731
    assert az.versus_perfect(first_free)["first"][2] > 0
