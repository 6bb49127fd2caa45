"""The shared layer of the deep learners (rl101._units, rl101._deep): each unit on its own.

The training loops of pg, ac, alphazero and fa call these units, so these tests cover the
loops' arithmetic (returns-to-go, sampling, one-hot inputs, initialisation, replay, the
result type). Fast: tiny inputs, seeded.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose, assert_array_equal

from rl101 import _deep, _units, ac, dqn, fa, pg
from rl101 import alphazero as az
from rl101.envs import games


# -- returns-to-go -------------------------------------------------------------------------
def test_returns_to_go_deck_numbers():
    # the SCOOL deck's Q_{k,t}: gamma = 0.9, rewards 1, 0, 2 -> 2.62, 1.8, 2.0
    assert_allclose(_units.returns_to_go([1, 0, 2], 0.9), [2.62, 1.8, 2.0])
    # completed by the value of the state where a time limit cut the episode
    assert_allclose(_units.returns_to_go([1, 0, 2], 0.9, last_value=10.0),
                    [2.62 + 0.9**3 * 10, 1.8 + 0.9**2 * 10, 2.0 + 0.9 * 10])


def test_returns_to_go_matches_the_definition_on_random_rewards():
    rng = np.random.default_rng(0)
    r = rng.normal(size=7)
    gamma = 0.8
    expected = [sum(gamma**(j - t) * r[j] for j in range(t, 7)) for t in range(7)]
    assert_allclose(_units.returns_to_go(r, gamma), expected)
    # runs side by side (time first) are each their own episode
    R = rng.normal(size=(7, 3))
    assert_allclose(_units.returns_to_go(R, gamma),
                    np.stack([_units.returns_to_go(R[:, k], gamma) for k in range(3)], 1))


def test_returns_to_go_restarts_at_episode_ends():
    # two episodes end to end: [1, 1 | 1, 1, 1]; nothing flows back across the boundary
    end = [False, True, False, False, True]
    G = _units.returns_to_go([1, 1, 1, 1, 1], 0.5, end=end)
    assert_allclose(G, [1.5, 1.0, 1.75, 1.5, 1.0])
    # last_value completes only the last episode
    G = _units.returns_to_go([1, 1, 1, 1, 1], 0.5, end=end, last_value=4.0)
    assert_allclose(G, [1.5, 1.0, 1.75 + 0.125 * 4, 1.5 + 0.25 * 4, 1.0 + 0.5 * 4])


def test_returns_to_go_is_pg_and_fa_returns():
    assert pg.returns_to_go is _units.returns_to_go
    batch = fa.Transitions(s=np.zeros(3, int), a=np.zeros(3, int), r=np.array([1.0, 2, 3]),
                           s2=np.zeros(3, int), terminated=np.array([False, True, True]),
                           end=np.array([False, True, True]))
    from rl101.fa.prediction import _returns

    assert_allclose(_returns(batch, 0.5), [2.0, 2.0, 3.0])


@pytest.mark.parametrize("bad, err", [({"gamma": 1.5}, ValueError),
                                      ({"rewards": np.zeros((2, 2, 2))}, ValueError),
                                      ({"end": [True]}, ValueError)])
def test_returns_to_go_rejects_bad_input(bad, err):
    kw = {"rewards": [1.0, 2.0], "gamma": 0.9, **bad}
    with pytest.raises(err):
        _units.returns_to_go(**kw)


# -- sampling --------------------------------------------------------------------------------
def test_invert_cdf_picks_the_interval_of_u():
    cdf = np.cumsum([0.2, 0.0, 0.5, 0.3])
    u = np.array([0.0, 0.19, 0.21, 0.69, 0.71, 0.999999])[:, None]
    assert_array_equal(_units.invert_cdf(np.broadcast_to(cdf, (6, 4)), u), [0, 0, 2, 2, 3, 3])
    # unnormalised rows are scaled by their sum
    assert_array_equal(_units.invert_cdf(cdf * 10, np.array([0.25])), 2)


def test_sample_index_draws_one_uniform_per_row():
    p = np.array([[0.1, 0.9], [0.5, 0.5], [1.0, 0.0]])
    a = _units.sample_index(p, np.random.default_rng(3))
    u = np.random.default_rng(3).random(3)
    assert_array_equal(a, [(np.cumsum(row) < x).sum() for row, x in zip(p, u, strict=True)])
    assert isinstance(_units.sample_index([0.0, 1.0], np.random.default_rng(0)), int)


def test_sample_index_frequencies():
    """Seeded: 20,000 draws of p = (0.2, 0.5, 0.3). Each count is Binomial(n, p_k), standard
    deviation at most sqrt(n / 4) = 71; a tolerance of 6 standard deviations (430) fails a
    correct sampler with probability below 3 * 2e-9."""
    p = np.array([0.2, 0.5, 0.3])
    n = 20_000
    a = _units.sample_index(np.broadcast_to(p, (n, 3)), np.random.default_rng(0))
    assert_allclose(np.bincount(a, minlength=3), n * p, atol=430)
    assert not np.any(_units.sample_index(np.broadcast_to([0.5, 0.0, 0.5], (2000, 3)),
                                          np.random.default_rng(1)) == 1)


def test_sample_categorical_is_softmax_sampling():
    logits = torch.log(torch.tensor([[0.2, 0.5, 0.3]]).repeat(20_000, 1))
    a = _deep.sample_categorical(logits, np.random.default_rng(0))
    # same bound as above: 6 standard deviations
    assert_allclose(np.bincount(a, minlength=3), 20_000 * np.array([0.2, 0.5, 0.3]), atol=430)
    same = _units.sample_index(torch.softmax(logits, -1).double().numpy(),
                               np.random.default_rng(0))
    assert_array_equal(a, same)


@pytest.mark.parametrize("bad", [[[-0.1, 1.1]], [[np.nan, 1.0]], np.zeros((2, 0)),
                                 np.zeros((2, 2, 2))])
def test_sample_index_rejects_bad_probabilities(bad):
    with pytest.raises(ValueError):
        _units.sample_index(bad, np.random.default_rng(0))
    with pytest.raises(TypeError):
        _units.sample_index([0.5, 0.5], 0)


# -- one-hot ---------------------------------------------------------------------------------
def test_one_hot_is_one_class_with_a_start():
    assert fa.OneHot is _units.OneHot
    code = _units.OneHot(3, start=5, dtype=np.float32)
    assert_array_equal(code(5), [1, 0, 0])
    assert_array_equal(code([7, 6]), [[0, 0, 1], [0, 1, 0]])
    assert code(6).dtype == np.float32
    with pytest.raises(ValueError, match="5..7"):
        code(4)
    with pytest.raises(TypeError):
        _units.OneHot(3, start=0.5)


def test_the_wrapper_and_the_encoder_use_the_one_hot_code():
    class Shifted(gym.Env):
        observation_space = gym.spaces.Discrete(3, start=-1)
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            return -1, {}

        def step(self, a):
            return 1, 0.0, True, False, {}

    env = dqn.OneHot(Shifted())
    assert_array_equal(env.reset()[0], [1, 0, 0])
    assert_array_equal(env.step(0)[0], [0, 0, 1])
    encode, n = _deep.observation_encoder(Shifted.observation_space)
    assert n == 3 and encode(0).dtype == np.float32
    assert_array_equal(encode(0), [0, 1, 0])


# -- initialisation and the seeded MLP ---------------------------------------------------------
def _g(seed=0):
    return _deep.torch_generator(np.random.default_rng(seed))


def test_uniform_initialisation_draws_from_the_generator_within_the_bounds():
    a, b = _deep.MLP(5, 2, 8, orthogonal=False, generator=_g(0)), \
        _deep.MLP(5, 2, 8, orthogonal=False, generator=_g(0))
    before = torch.random.get_rng_state()
    c = _deep.MLP(5, 2, 8, orthogonal=False, generator=_g(1))
    assert torch.equal(before, torch.random.get_rng_state())  # the global RNG is untouched
    for (name, p), q, r in zip(a.named_parameters(), b.parameters(), c.parameters(),
                               strict=True):
        assert torch.equal(p, q), name
        assert not torch.equal(p, r), name
    for layer in (m for m in a.modules() if isinstance(m, torch.nn.Linear)):
        bound = 1 / np.sqrt(layer.in_features)
        u = torch.cat([layer.weight.detach().ravel(), layer.bias.detach()]).abs() / bound
        assert float(u.max()) <= 1.0
        # uniform on [-b, b]: at least 18 values per layer, all below b / 4 with probability
        # 0.25**18 < 1e-10 (a narrower initialisation fails)
        assert float(u.max()) > 0.25


def test_orthogonal_initialisation_gains_and_zero_biases():
    net = _deep.MLP(6, 3, 8, orthogonal=True, out_gain=0.01, generator=_g(0))
    layers = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    for i, layer in enumerate(layers):
        W = layer.weight.detach().double()
        gain = 0.01 if i == len(layers) - 1 else np.sqrt(2)
        small = min(W.shape)
        gram = W @ W.T if W.shape[0] == small else W.T @ W
        assert_allclose(gram.numpy(), gain**2 * np.eye(small), atol=1e-5)
        assert_array_equal(layer.bias.detach().numpy(), 0)


def test_qnetwork_is_the_uniform_relu_mlp():
    q = dqn.QNetwork(4, 2, (8, 6), generator=_g(2))
    m = _deep.MLP(4, 2, (8, 6), activation="relu", orthogonal=False, generator=_g(2))
    assert q.state_dict().keys() == m.state_dict().keys()
    for k, v in q.state_dict().items():
        assert torch.equal(v, m.state_dict()[k]), k
    x = torch.ones(3, 4)
    assert torch.equal(q(x), m(x))
    assert isinstance(ac.MLP(2, 2, 4, activation="relu", generator=_g()).net[1],
                      torch.nn.ReLU)
    with pytest.raises(ValueError):
        _deep.MLP(2, 2, 4, activation="sigmoid")


def test_policy_value_net_uses_the_shared_initialisation():
    net = az.PolicyValueNet(18, 9, 16, generator=_g(4))
    other = torch.nn.Sequential(torch.nn.Linear(18, 16), torch.nn.Linear(16, 16),
                                torch.nn.Linear(16, 9), torch.nn.Linear(16, 1))
    _deep.init_linear_(other, _g(4))
    for p, q in zip(net.parameters(), other.parameters(), strict=True):
        assert torch.equal(p, q)


# -- the ring buffer -------------------------------------------------------------------------
def test_ring_buffer_overwrites_the_oldest_and_holds_vector_actions():
    buf = _deep.ReplayBuffer(3, 2, act_dim=2)
    for i in range(5):
        slot = buf.add([i, i], [i, -i], float(i), [i + 1, i + 1], i == 4)
        assert slot == i % 3
    assert len(buf) == 3
    # slots 0, 1, 2 hold transitions 3, 4, 2
    assert_array_equal(buf.reward, [3, 4, 2])
    assert_array_equal(buf.action, [[3, -3], [4, -4], [2, -2]])
    assert_array_equal(buf.terminated, [0, 1, 0])
    b = buf.sample(64, np.random.default_rng(0))
    assert b.action.shape == (64, 2) and b.action.dtype == np.float32
    assert set(b.reward.tolist()) <= {2.0, 3.0, 4.0}
    assert_array_equal(b.action[:, 0], b.reward)
    discrete = _deep.ReplayBuffer(2, 1)
    discrete.add([0.0], 1, 0.0, [1.0], False)
    assert discrete.action.dtype == np.int64


def test_ring_puts_batches_in_a_circle_and_samples_the_filled_slots():
    ring = _deep.Ring(5, x=((2,), np.float32), z=((), np.float32))
    assert_array_equal(ring.put(x=np.ones((3, 2)), z=[0, 1, 2]), [0, 1, 2])
    assert (ring.pos, len(ring)) == (3, 3)
    # a batch that runs past the end wraps around and overwrites the oldest rows
    assert_array_equal(ring.put(x=np.zeros((4, 2)), z=[3, 4, 5, 6]), [3, 4, 0, 1])
    assert_array_equal(ring.z, [5, 6, 2, 3, 4])
    assert (ring.pos, len(ring)) == (2, 5)
    # more rows than the capacity: the last five stay, in ring order
    ring.put(x=np.zeros((7, 2)), z=np.arange(10, 17))
    assert_array_equal(ring.z, [13, 14, 15, 16, 12])   # slots 2, 3, 4, 0, 1, 2, 3
    # uniform among the filled slots only, with replacement, from rng
    half = _deep.Ring(10, z=((), np.int64))
    half.put(z=np.arange(4))
    slots = half.sample_slots(4000, np.random.default_rng(1))
    assert_array_equal(slots, np.random.default_rng(1).integers(4, size=4000))
    assert set(slots.tolist()) == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="fields x, z"):
        ring.put(x=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="empty"):
        _deep.Ring(3, z=((), float)).sample_slots(1, np.random.default_rng(0))


def test_replay_and_alphazero_use_the_one_ring(monkeypatch):
    assert issubclass(dqn.ReplayBuffer, _deep.Ring)
    puts = []

    class Spy(_deep.Ring):
        def put(self, **rows):
            puts.append((self.capacity, len(rows["z"])))
            return super().put(**rows)

    import rl101.alphazero.training as training

    monkeypatch.setattr(training, "Ring", Spy)
    t = az.train("tictactoe", rng=np.random.default_rng(0), n_iterations=2,
                 games_per_iteration=2, n_simulations=4, hidden=8, batch_size=8,
                 steps_per_iteration=1, buffer_size=40, augment=False)
    assert [c for c, _ in puts] == [40, 40]
    assert [n for _, n in puts] == np.diff([0, *t.history["positions"]]).tolist()


# -- the critic's loss ------------------------------------------------------------------------
def test_value_loss_clips_the_new_value_around_the_old_one():
    v = torch.tensor([0.0, 1.0, 3.0, -2.0], requires_grad=True)
    G, old = torch.tensor([1.0, 1.0, 0.0, 0.0]), torch.zeros(4)
    assert_allclose(_deep.value_loss(v, G).item(), (1 + 0 + 9 + 4) / 4)
    # per sample max((G - V)^2, (G - old - clip(V - old, -0.5, 0.5))^2):
    # max(1, 1), max(0, 0.25), max(9, 0.25), max(4, 0.25) -- the last clips from below
    clipped = _deep.value_loss(v, G, old, clip=0.5)
    assert_allclose(clipped.item(), (1 + 0.25 + 9 + 4) / 4)
    clipped.backward()
    # the gradient flows through the larger branch: d/dV (G - V)^2 / 4 where it is unclipped,
    # 0 where the clipped branch (a constant beyond the clip) is the larger one
    assert_allclose(v.grad.numpy(), [-0.5, 0.0, 1.5, -1.0])
    with pytest.raises(ValueError, match=r"target \(3,\) must have the shape of value \(4,\)"):
        _deep.value_loss(v, G[:3])


# -- one result type -------------------------------------------------------------------------
def test_one_trained_type_acts_by_its_kind():
    g = _g(0)
    q_net = dqn.QNetwork(3, 2, 4, generator=g)
    with torch.no_grad():
        q_net.net[-1].bias.copy_(torch.tensor([0.0, 100.0]))
        q_net.net[-1].weight.zero_()
    encode, _ = _deep.observation_encoder(gym.spaces.Discrete(3))
    hist = np.zeros(0, dtype=_deep.HISTORY_DTYPE)
    t = _deep.Trained({"q_net": q_net}, hist, np.zeros(0), encode, {}, kind="q")
    assert t.act(1) == 1 and t.q_net is q_net
    Q, pi = t.greedy_table(3)
    assert_array_equal(pi, [1, 1, 1])
    assert_allclose(Q[:, 1], 100.0)
    # logits: the argmax, the softmax, the critic's value
    actor = _deep.MLP(3, 2, 4, generator=g)
    critic = _deep.MLP(3, 1, 4, generator=g)
    with torch.no_grad():
        actor.net[-1].bias.copy_(torch.tensor([2.0, 0.0]))
        actor.net[-1].weight.zero_()
        critic.net[-1].bias.fill_(7.0)
        critic.net[-1].weight.zero_()
    t = _deep.Trained({"actor": actor, "critic": critic}, hist, np.zeros(0), encode, {})
    assert t.act(0) == 0
    assert_allclose(t.probs(0), [np.exp(2) / (1 + np.exp(2)), 1 / (1 + np.exp(2))], rtol=1e-6)
    assert t.value(2) == pytest.approx(7.0)
    with pytest.raises(AttributeError, match="actor, critic"):
        t.q_net  # noqa: B018
    with pytest.raises(ValueError, match="kind"):
        t.q(0)
    no_baseline = _deep.Trained({"policy_net": actor, "value_net": None}, hist, np.zeros(0),
                                encode, {})
    with pytest.raises(ValueError, match="no value network"):
        no_baseline.value(0)
    for module in (dqn, pg, ac, az):
        assert module.Trained is _deep.Trained


def test_trained_game_kind_reads_the_policy_value_net():
    game = games.TicTacToe()
    net = az.PolicyValueNet(2 * game.rows * game.cols, game.n_actions, 8, generator=_g(0))
    with torch.no_grad():
        net.policy_head.weight.zero_()
        net.policy_head.bias.copy_(torch.arange(9, dtype=torch.float32))  # prefers cell 8
    t = _deep.Trained({"net": net}, np.zeros(0, az.HISTORY_DTYPE), np.zeros(0), None,
                      {"c_puct": 1.5}, kind="game", game=game)
    state = game.initial()
    assert t.act(state) == 8
    p = t.policy(state)
    assert_allclose(p.sum(), 1.0)
    occupied = game.play(state, 8)
    assert t.act(occupied) == 7          # cell 8 is taken: the best legal prior
    assert p[8] > p[7] > p[0]
    assert -1.0 <= t.value(state) <= 1.0
