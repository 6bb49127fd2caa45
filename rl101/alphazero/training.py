r"""AlphaZero's self-play and training loop; part of :mod:`rl101.alphazero`.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numpy as np
import torch

from rl101._deep import Ring, Trained
from rl101._units import sample_index
from rl101.alphazero.network import PolicyValueNet, _check_count, loss_terms
from rl101.alphazero.search import BatchMCTS, network_evaluator, visit_policy
from rl101.envs import games as _games


# -- self-play -------------------------------------------------------------------------------
class SelfPlayData(NamedTuple):
    """``states`` (n, 2) int64, ``pi`` (n, A) the search's visit distributions, ``z`` (n,) the
    outcome for the player to move in each state, game after game (``lengths[g]`` positions
    each, in the order played); ``outcomes`` (n_games,) for the first player."""

    states: np.ndarray
    pi: np.ndarray
    z: np.ndarray
    outcomes: np.ndarray
    lengths: np.ndarray


def self_play(game: _games.Game, evaluate: Callable, *, n_games: int, n_simulations: int,
              rng: np.random.Generator, c_puct: float = 1.5, temperature_moves: int = 2,
              dirichlet_alpha: float | None = 1.0,
              dirichlet_epsilon: float = 0.25) -> SelfPlayData:
    r"""Play ``n_games`` games of the search against itself, all at once (one
    :class:`BatchMCTS` over the unfinished games per move).

    At every move: search (with root noise), record ``(s, \pi)`` with :math:`\pi` the visit
    distribution at :math:`\tau = 1`, play a move drawn from :math:`\pi` for the first
    ``temperature_moves`` moves of the game and the most visited move (:math:`\tau \to 0`)
    after. At the end, :math:`z = \pm 1, 0` **from the point of view of the player to move in
    each recorded state**: the winner's states get +1, the loser's -1.
    """
    mcts = BatchMCTS(game, evaluate, c_puct=c_puct, dirichlet_alpha=dirichlet_alpha,
                     dirichlet_epsilon=dirichlet_epsilon)
    states = game.initial_batch(n_games)
    live = np.ones(n_games, dtype=bool)
    rec_s, rec_pi, rec_game, rec_ply = [], [], [], []
    outcomes = np.zeros(n_games)
    lengths = np.zeros(n_games, dtype=np.int64)
    ply = 0
    while live.any():
        idx = np.flatnonzero(live)
        N, _ = mcts.search(states[idx], n_simulations, rng)
        pi = visit_policy(N, 1.0)
        # the move: drawn from the tau = 1 visit policy for the first moves, then from the
        # greedy one (ties broken at random); one uniform per game either way
        a = sample_index(pi if ply < temperature_moves else visit_policy(N, 0.0), rng)
        rec_s.append(states[idx].copy())
        rec_pi.append(pi)
        rec_game.append(idx)
        rec_ply.append(np.full(len(idx), ply))
        states[idx] = game.play_batch(states[idx], a)
        ply += 1
        done, v = game.terminal_batch(states[idx])
        fin = idx[done]
        # v is for the player to move now, who did not make the last move; the mover of ply
        # `ply - 1` gets -v; the first player moved at the even plies
        last_mover_first = (ply - 1) % 2 == 0
        outcomes[fin] = -v[done] if last_mover_first else v[done]
        lengths[fin] = ply
        live[fin] = False
    S = np.concatenate(rec_s)
    PI = np.concatenate(rec_pi)
    G = np.concatenate(rec_game)
    K = np.concatenate(rec_ply)
    z = np.where(K % 2 == 0, outcomes[G], -outcomes[G])
    order = np.lexsort((K, G))  # game by game, move by move
    return SelfPlayData(S[order], PI[order], z[order], outcomes, lengths)


# -- training --------------------------------------------------------------------------------
#: one row per training iteration
HISTORY_DTYPE = np.dtype([("iteration", np.int64), ("games", np.int64),
                          ("positions", np.int64), ("loss", np.float64),
                          ("value_loss", np.float64), ("policy_loss", np.float64),
                          ("first_player_score", np.float64), ("seconds", np.float64)])


def train(game, *, rng: np.random.Generator, n_iterations: int = 30,
          games_per_iteration: int = 64, n_simulations: int = 50, c_puct: float = 1.5,
          temperature_moves: int | None = None, dirichlet_alpha: float = 1.0,
          dirichlet_epsilon: float = 0.25, hidden: int = 128, lr: float = 2e-3,
          c: float = 1e-4, batch_size: int = 256, steps_per_iteration: int | None = None,
          buffer_size: int = 20000, augment: bool = True, time_budget: float | None = None,
          cpu_budget: float | None = None, net: PolicyValueNet | None = None,
          threads: int | None = 1,
          progress: bool = False) -> Trained:
    r"""AlphaZero: alternate self-play and optimisation.

    Each iteration plays ``games_per_iteration`` games of :func:`self_play` (``n_simulations``
    per move, guided by the current network), adds their :math:`(s, \pi, z)` triples (and
    their symmetric copies when ``augment``) to a FIFO buffer of ``buffer_size`` positions, then
    takes ``steps_per_iteration`` Adam steps (default: two passes over the new positions,
    symmetric copies included) on
    minibatches of ``batch_size`` drawn uniformly from the buffer, minimising
    :func:`alphazero_loss` with weight ``c`` on :math:`\lVert\theta\rVert^2`. Stops after
    ``n_iterations`` or once ``time_budget`` seconds (wall clock) or ``cpu_budget`` seconds of
    this process's CPU time have passed.

    ``game``: a :class:`~rl101.envs.games.Game` or its name. Randomness from ``rng`` only (the
    network's weights from a ``torch.Generator`` seeded from it). ``threads``: torch's threads
    while training (restored after; ``None``: unchanged). Returns :class:`Trained`.
    """
    from rl101 import _checks
    from rl101._deep import torch_threads

    _checks.check_rng(rng, "train")
    for name in ("n_iterations", "games_per_iteration", "n_simulations", "hidden",
                 "batch_size", "buffer_size"):
        _checks.check_positive_int(locals()[name], name, "train")
    if steps_per_iteration is not None:
        _checks.check_positive_int(steps_per_iteration, "steps_per_iteration", "train")
    if temperature_moves is not None:
        _check_count(temperature_moves, "temperature_moves", zero=True)
    _checks.check_positive(lr, "lr", "train")
    _checks.check_positive(c_puct, "c_puct", "train")
    if _checks.check_number(c, "c", "train") < 0:
        raise ValueError(f"train: the L2 weight c must be >= 0; got {c}")
    _checks.check_positive(dirichlet_alpha, "dirichlet_alpha", "train")
    _checks.check_unit(dirichlet_epsilon, "dirichlet_epsilon", "train")

    with torch_threads(threads):
        return _train(**{k: v for k, v in locals().items()
                         if k not in ("torch_threads", "threads", "_checks", "name")})


def _train(game, *, rng, n_iterations, games_per_iteration, n_simulations, c_puct,
           temperature_moves, dirichlet_alpha, dirichlet_epsilon, hidden, lr, c, batch_size,
           steps_per_iteration, buffer_size, augment, time_budget, cpu_budget, net, progress):
    from tqdm.auto import tqdm

    game = _games.make_game(game)
    A = game.n_actions
    if temperature_moves is None:
        temperature_moves = 9 if A == 9 else 10  # tic-tac-toe: the whole game at tau = 1
    gen = torch.Generator().manual_seed(int(rng.integers(2**63)))
    if net is None:
        net = PolicyValueNet(2 * game.rows * game.cols, A, hidden, generator=gen)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    evaluate = network_evaluator(net, game)
    # the training positions: a FIFO ring of buffer_size (encoded state, pi, z, legal moves)
    memory = Ring(buffer_size, x=((2 * game.rows * game.cols,), np.float32),
                  pi=((A,), np.float32), z=((), np.float32), legal=((A,), bool))
    rows, losses = [], []
    t0, c0 = time.perf_counter(), time.process_time()
    n_games = n_positions = 0
    bar = tqdm(total=n_iterations, disable=not progress, desc="alphazero")
    for it in range(n_iterations):
        net.eval()
        data = self_play(game, evaluate, n_games=games_per_iteration,
                         n_simulations=n_simulations, rng=rng, c_puct=c_puct,
                         temperature_moves=temperature_moves, dirichlet_alpha=dirichlet_alpha,
                         dirichlet_epsilon=dirichlet_epsilon)
        n_games += games_per_iteration
        n_positions += len(data.z)
        xs, pis, zs = [data.states], [data.pi], [data.z]
        if augment:
            xs, pis, zs = [], [], []
            for s, p, z in zip(data.states, data.pi, data.z, strict=True):
                for s2, p2 in game.symmetries((int(s[0]), int(s[1])), p)[1:]:
                    xs.append(np.array([s2]))
                    pis.append(p2[None])
                    zs.append(np.array([z]))
            xs, pis, zs = [data.states] + xs, [data.pi] + pis, [data.z] + zs
        S, PI, Z = np.concatenate(xs), np.concatenate(pis), np.concatenate(zs)
        X, L = game.encode_batch(S), game.legal_batch(S)
        n_new = len(Z)
        memory.put(x=X, pi=PI, z=Z, legal=L)
        net.train()
        steps = steps_per_iteration or max(1, 2 * n_new // batch_size)
        sums = np.zeros(3)
        for _ in range(steps):
            b = memory.sample_slots(batch_size, rng)
            logits, v = net(torch.as_tensor(memory.x[b]))
            terms = loss_terms(logits, v, torch.as_tensor(memory.pi[b]),
                               torch.as_tensor(memory.z[b]), params=list(net.parameters()),
                               c=c, legal=torch.as_tensor(memory.legal[b]))
            opt.zero_grad()
            terms["loss"].backward()
            opt.step()
            step_terms = [terms["loss"].item(), terms["value"].item(), terms["policy"].item()]
            losses.append(step_terms[0])
            sums += step_terms
        net.eval()
        sums /= steps
        rows.append((it, n_games, n_positions, sums[0], sums[1], sums[2],
                     float(data.outcomes.mean()), time.perf_counter() - t0))
        bar.update(1)
        if time_budget is not None and time.perf_counter() - t0 > time_budget:
            break
        if cpu_budget is not None and time.process_time() - c0 > cpu_budget:
            break
    bar.close()
    info = {"c_puct": c_puct, "n_simulations": n_simulations, "games": n_games,
            "positions": n_positions, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0, "iterations": len(rows),
            "temperature_moves": temperature_moves}
    return Trained({"net": net}, np.array(rows, dtype=HISTORY_DTYPE),
                   np.array(losses, dtype=float), None, info, kind="game",
                   game=game)
