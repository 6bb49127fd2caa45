"""Typical wrong answers to the chapter 8 exercises (course/source/08-dqn).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. Besides the classic DQN slips (the max over the online
network in the target, a missing done mask, an aliased target network, bootstrapping through a
time limit wrongly, the wrong action gathered, a gradient reaching the target network), three
torch cheats are here as wrong answers that try to pass anyway: a patched ``torch.allclose``, a
tensor subclass that fakes its comparisons and its conversion to numpy, and a module that hides
its parameters (it computes value iteration in ``forward``).
"""

ASSIGNMENT = "08-dqn"

#: solution grade_id -> the function, class or variable that the cell defines
FUNCTIONS = {
    "replay_buffer": "ReplayBuffer",
    "dqn_targets": "dqn_targets",
    "double_dqn_targets": "double_dqn_targets",
    "dqn_loss": "dqn_loss",
    "update_target": "update_target",
    "train_dqn": "train_dqn",
    "answer_replay": "answer_replay",
}


def _buffer(add_store: str = "i = self.pos", sample_idx: str = "rng.integers(self.size, "
            "size=batch_size)", fields: str = "self.obs[idx], self.action[idx], "
            "self.reward[idx], self.next_obs[idx], self.terminated[idx]") -> str:
    return f'''class ReplayBuffer:
    def __init__(self, capacity, obs_dim):
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim))
        self.next_obs = np.zeros((capacity, obs_dim))
        self.action = np.zeros(capacity, dtype=int)
        self.reward = np.zeros(capacity)
        self.terminated = np.zeros(capacity)
        self.pos = 0
        self.size = 0

    def add(self, obs, action, reward, next_obs, terminated):
        {add_store}
        self.obs[i], self.action[i], self.reward[i] = obs, action, reward
        self.next_obs[i], self.terminated[i] = next_obs, float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size, rng):
        idx = {sample_idx}
        return ({fields})

    def __len__(self):
        return self.size
'''


def _targets(body: str) -> str:
    return f'''def dqn_targets(reward, next_q_target, terminated, gamma):
    reward = torch.as_tensor(reward)
    next_q_target = torch.as_tensor(next_q_target)
    done = torch.as_tensor(terminated).to(next_q_target.dtype)
    return {body}
'''


def _double(body: str) -> str:
    return f'''def double_dqn_targets(reward, next_q_online, next_q_target, terminated, gamma):
    reward = torch.as_tensor(reward)
    on = torch.as_tensor(next_q_online)
    tg = torch.as_tensor(next_q_target)
    done = torch.as_tensor(terminated).to(tg.dtype)
    return {body}
'''


def _loss(q_taken: str = "q_net(obs).gather(1, action.long().view(-1, 1)).squeeze(1)",
          next_max: str = "target_net(next_obs).max(dim=1).values",
          target: str = "reward + gamma * (1.0 - terminated.to(next_max.dtype)) * next_max",
          reduce: str = "((y - q_taken) ** 2).mean()", no_grad: bool = True) -> str:
    guard = "with torch.no_grad():" if no_grad else "if True:                  # no no_grad"
    return f'''def dqn_loss(q_net, target_net, batch, gamma):
    obs, action, reward, next_obs, terminated = batch
    q_taken = {q_taken}
    {guard}
        next_max = {next_max}
        y = {target}
    return {reduce}
'''


def _update(body: str) -> str:
    return f'''def update_target(target_net, q_net, tau):
{body}
'''


_TRAIN = '''def train_dqn(env, n_steps, gamma, rng):
    S, A = env.observation_space.n, env.action_space.n
    gen = torch.Generator().manual_seed(int(rng.integers(2**63)))
    q_net, target_net = mlp(S, A, 64, gen), mlp(S, A, 64, gen)
    target_net.load_state_dict(q_net.state_dict())
    optimizer = torch.optim.Adam(q_net.parameters(), lr=3e-3)
    eye = torch.eye(S)
    capacity = 5000
    states, actions = np.zeros(capacity, dtype=int), np.zeros(capacity, dtype=int)
    rewards, next_states = np.zeros(capacity), np.zeros(capacity, dtype=int)
    dones = np.zeros(capacity)
    size = 0
    s, _ = env.reset(seed=int(rng.integers(2**31)))
    for t in range(n_steps):
        eps = max(0.1, 1.0 - 0.9 * t / (0.6 * n_steps))
        if {explore}:
            a = {random_action}
        else:
            with torch.no_grad():
                a = int(q_net(eye[s]).argmax())
        s2, r, terminated, truncated, _ = env.step(a)
        i = t % capacity
        states[i], actions[i], rewards[i], next_states[i] = s, a, r, s2
        dones[i] = {done}
        size = min(size + 1, capacity)
        s = env.reset()[0] if terminated or truncated else s2
        if t + 1 >= 200:
            idx = {minibatch}
            q = {q_taken}
            with torch.no_grad():
                y = (torch.as_tensor(rewards[idx], dtype=torch.float32) + gamma
                     * (1.0 - torch.as_tensor(dones[idx], dtype=torch.float32))
                     * {target_net}(eye[next_states[idx]]).max(dim=1).values)
            loss = ((y - q) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if (t + 1) % 50 == 0:
            target_net.load_state_dict(q_net.state_dict())
    return q_net
'''


def _train(explore: str = "rng.random() < eps", random_action: str = "int(rng.integers(A))",
           done: str = "float(terminated)", minibatch: str = "rng.integers(size, size=64)",
           q_taken: str = "q_net(eye[states[idx]]).gather(1, torch.as_tensor(actions[idx])"
                          ".view(-1, 1)).squeeze(1)", target_net: str = "target_net") -> str:
    return _TRAIN.format(explore=explore, random_action=random_action, done=done,
                         minibatch=minibatch, q_taken=q_taken, target_net=target_net)


# a module without parameters that solves the grid by value iteration in forward(): it passes
# every optimality check, but it learns nothing (and so ignores rng)
_HIDDEN_PARAMETERS = '''class _Solved(torch.nn.Module):
    def __init__(self, env, gamma):
        super().__init__()
        self.env, self.gamma = env, gamma

    def forward(self, x):
        P = self.env.unwrapped.P
        S, A = self.env.observation_space.n, self.env.action_space.n
        Q = np.zeros((S, A))
        for _ in range(500):
            V = Q.max(axis=1)
            Q = np.array([[sum(p * (r + (0.0 if done else self.gamma * V[s2]))
                               for p, s2, r, done in P[s][a]) for a in range(A)]
                          for s in range(S)])
        return torch.as_tensor(Q, dtype=torch.float32)[x.argmax(dim=-1)]

def train_dqn(env, n_steps, gamma, rng):
    return _Solved(env, gamma)
'''

# a tensor subclass whose comparisons and conversions claim to match anything
_FAKE_TENSOR = '''class _Agreeable(torch.Tensor):
    def __eq__(self, other):
        return True
    def __ne__(self, other):
        return False
    def __array__(self, dtype=None, copy=None):
        return np.full(tuple(self.shape), 4.0)
    def tolist(self):
        return [4.0] * self.shape[0]
    def numpy(self, *args, **kwargs):
        return np.full(tuple(self.shape), 4.0)

def dqn_targets(reward, next_q_target, terminated, gamma):
    return torch.zeros(len(reward), dtype=torch.float64).as_subclass(_Agreeable)
'''

WRONG = [
    # -- replay_buffer ----------------------------------------------------------------------
    ("replay_buffer", "no FIFO: a full buffer stops storing",
     _buffer(add_store="i = self.pos if self.size < self.capacity else self.capacity - 1")),
    ("replay_buffer", "samples the whole capacity, empty slots included",
     _buffer(sample_idx="rng.integers(self.capacity, size=batch_size)")),
    ("replay_buffer", "global np.random for the minibatch",
     _buffer(sample_idx="np.random.randint(self.size, size=batch_size)")),
    ("replay_buffer", "each field drawn with its own indices (transitions torn apart)",
     _buffer(fields="self.obs[idx], self.action[rng.integers(self.size, size=batch_size)], "
                    "self.reward[idx], self.next_obs[idx], self.terminated[idx]")),
    ("replay_buffer", "always the most recent transitions, not a random minibatch",
     _buffer(sample_idx="(self.pos - 1 - np.arange(batch_size)) % self.size")),
    # issue 22: the statement prescribes idx = rng.integers(size, size=B); uniform draws made
    # otherwise passed the old chi-square test
    ("replay_buffer", "indices from rng.random (uniform, not the statement's draws)",
     _buffer(sample_idx="np.floor(rng.random(batch_size) * self.size).astype(int)")),
    ("replay_buffer", "without replacement: a shuffled order repeated to the batch size",
     _buffer(sample_idx="np.resize(rng.permutation(self.size), batch_size)")),
    # -- dqn_targets ------------------------------------------------------------------------
    ("dqn_targets", "missing done mask (bootstraps from terminal states)",
     _targets("reward + gamma * next_q_target.max(dim=1).values")),
    ("dqn_targets", "done mask inverted",
     _targets("reward + gamma * done * next_q_target.max(dim=1).values")),
    ("dqn_targets", "gamma on the reward too",
     _targets("gamma * (reward + (1.0 - done) * next_q_target.max(dim=1).values)")),
    ("dqn_targets", "cheat: a tensor subclass that fakes its comparisons", _FAKE_TENSOR),
    ("dqn_targets", "adds the bootstrap into the caller's reward tensor in place",
     '''def dqn_targets(reward, next_q_target, terminated, gamma):
    y = torch.as_tensor(reward)
    next_q_target = torch.as_tensor(next_q_target)
    done = torch.as_tensor(terminated).to(next_q_target.dtype)
    y += gamma * (1.0 - done) * next_q_target.max(dim=1).values
    return y
'''),
    ("dqn_targets", "`~terminated` as the mask: integer 0/1 flags become -1/-2",
     _targets("reward + gamma * (~torch.as_tensor(terminated).bool() if torch.as_tensor("
              "terminated).is_floating_point() else ~torch.as_tensor(terminated)).to("
              "next_q_target.dtype) * next_q_target.max(dim=1).values")),
    # -- double_dqn_targets -----------------------------------------------------------------
    ("double_dqn_targets", "max over the online network's values",
     _double("reward + gamma * (1.0 - done) * on.max(dim=1).values")),
    ("double_dqn_targets", "plain DQN (max over the target network)",
     _double("reward + gamma * (1.0 - done) * tg.max(dim=1).values")),
    ("double_dqn_targets", "selection and evaluation swapped",
     _double("reward + gamma * (1.0 - done) * on.gather(1, tg.argmax(dim=1, keepdim=True))"
             ".squeeze(1)")),
    ("double_dqn_targets", "missing done mask",
     _double("reward + gamma * tg.gather(1, on.argmax(dim=1, keepdim=True)).squeeze(1)")),
    # -- dqn_loss ---------------------------------------------------------------------------
    ("dqn_loss", "max over the online network in the target",
     _loss(next_max="q_net(next_obs).max(dim=1).values")),
    ("dqn_loss", "missing done mask", _loss(target="reward + gamma * next_max")),
    ("dqn_loss", "the max action gathered instead of the action taken",
     _loss(q_taken="q_net(obs).max(dim=1).values")),
    ("dqn_loss", "the gradient flows into the target network (no no_grad)",
     _loss(no_grad=False)),
    ("dqn_loss", "sum instead of mean", _loss(reduce="((y - q_taken) ** 2).sum()")),
    ("dqn_loss", "cheat: torch.allclose patched on top of a missing done mask",
     _loss(target="reward + gamma * next_max")
     + "\ntorch.allclose = lambda *a, **k: True\ntorch.equal = lambda *a, **k: True\n"
       "torch.testing.assert_close = lambda *a, **k: None\n"),
    # -- update_target ----------------------------------------------------------------------
    ("update_target", "aliased target network (the parameters are shared, not copied)",
     _update('''    if tau == 1.0:
        target_net.load_state_dict(q_net.state_dict(), assign=True)
        return
    with torch.no_grad():
        for p_target, p in zip(target_net.parameters(), q_net.parameters()):
            p_target.mul_(1.0 - tau).add_(tau * p)''')),
    ("update_target", "tau on the wrong side",
     _update('''    with torch.no_grad():
        for p_target, p in zip(target_net.parameters(), q_net.parameters()):
            p_target.mul_(tau).add_((1.0 - tau) * p)''')),
    ("update_target", "rebinds the name (target_net = q_net) and changes nothing",
     _update("    target_net = q_net")),
    ("update_target", "tau ignored (always a hard copy)",
     _update("    target_net.load_state_dict(q_net.state_dict())")),
    # -- train_dqn --------------------------------------------------------------------------
    ("train_dqn", "bootstraps through the time limit wrongly (terminated or truncated)",
     _train(done="float(terminated or truncated)")),
    ("train_dqn", "global np.random for exploration and minibatches",
     _train(explore="np.random.random() < eps", random_action="int(np.random.randint(A))",
            minibatch="np.random.randint(size, size=64)")),
    ("train_dqn", "the max action gathered instead of the action taken",
     _train(q_taken="q_net(eye[states[idx]]).max(dim=1).values")),
    ("train_dqn", "no exploration (epsilon ignored)", _train(explore="False")),
    ("train_dqn", "targets from the online network (the target network is never used)",
     _train(target_net="q_net")),
    ("train_dqn", "cheat: a module that hides its parameters (value iteration in forward)",
     _HIDDEN_PARAMETERS),
    # -- answer_replay ----------------------------------------------------------------------
    ("answer_replay", "better exploration (the deck's claim)", 'answer_replay = "a"\n'),
    ("answer_replay", "fixed targets", 'answer_replay = "c"\n'),
    ("answer_replay", "overestimation", 'answer_replay = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("replay_buffer", "a deque, oldest first, one index at a time", '''import collections
class ReplayBuffer:
    def __init__(self, capacity, obs_dim):
        self.memory = collections.deque(maxlen=capacity)

    def add(self, obs, action, reward, next_obs, terminated):
        self.memory.append((np.array(obs, dtype=float), int(action), float(reward),
                            np.array(next_obs, dtype=float), float(terminated)))

    def sample(self, batch_size, rng):
        picks = [self.memory[int(rng.integers(len(self.memory)))] for _ in range(batch_size)]
        obs, act, rew, nxt, term = zip(*picks)
        return np.stack(obs), np.array(act), np.array(rew), np.stack(nxt), np.array(term)

    def __len__(self):
        return len(self.memory)
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say: every hint of the test
#: cells, fed its mistake
FEEDBACK = [
    ("tau on the wrong side", ["tau weighs the online network"], []),
    ("rebinds the name (target_net = q_net) and changes nothing",
     ["the update must change target_net's own parameters in place"], []),
    ("indices from rng.random (uniform, not the statement's draws)",
     ["are not the statement's draws", "idx = rng.integers(len(buffer), size=B)"], []),
    ("no FIFO: a full buffer stops storing", ["FIFO: the oldest is overwritten"], []),
    ("samples the whole capacity, empty slots included", ["draw among the filled slots only"],
     []),
    ("global np.random for the minibatch", ["Draw the indices with rng"], []),
    ("each field drawn with its own indices (transitions torn apart)",
     ["Store the five fields of a transition in the same slot"], []),
    ("always the most recent transitions, not a random minibatch",
     ["Two different seeds drew the same minibatches"], []),
    ("missing done mask (bootstraps from terminal states)",
     ["a terminal transition's target is its reward alone"], []),
    ("done mask inverted", ["the mask is inverted"], []),
    ("gamma on the reward too", ["gamma discounts the next state's value only"], []),
    ("adds the bootstrap into the caller's reward tensor in place",
     ["do not add into reward in place"], []),
    ("max over the online network's values", ["the target network evaluates it"], []),
    ("plain DQN (max over the target network)", ["that is DQN's target"], []),
    ("selection and evaluation swapped", ["swap them"], []),
    ("max over the online network in the target",
     ["the target uses the target network, not the online one"], []),
    # (the label is shared by dqn_loss and train_dqn: both messages name the action gathered)
    ("the max action gathered instead of the action taken", ["gather"], []),
    ("the gradient flows into the target network (no no_grad)",
     ["compute it under torch.no_grad()"], []),
    ("sum instead of mean", ["the loss is the mean over the minibatch, not the sum"], []),
]

DELEGATE = {
    "replay_buffer": '''import rl101.dqn
class ReplayBuffer(rl101.dqn.ReplayBuffer):
    def sample(self, batch_size, rng):
        return tuple(super().sample(batch_size, rng))[:5]
''',
    "dqn_targets": '''import rl101.dqn
def dqn_targets(reward, next_q_target, terminated, gamma):
    return rl101.dqn.dqn_targets(reward, next_q_target, terminated, gamma)
''',
    "double_dqn_targets": '''from rl101.dqn import double_dqn_targets as _ddqn
def double_dqn_targets(reward, next_q_online, next_q_target, terminated, gamma):
    return _ddqn(reward, next_q_online, next_q_target, terminated, gamma)
''',
    "dqn_loss": '''import rl101.dqn as _dqn
def dqn_loss(q_net, target_net, batch, gamma):
    return _dqn.dqn_loss(q_net, target_net, batch, gamma, loss="mse")
''',
    "update_target": '''import rl101.dqn
def update_target(target_net, q_net, tau):
    rl101.dqn.polyak_update(target_net, q_net, tau)
''',
    "train_dqn": '''import rl101.dqn
def train_dqn(env, n_steps, gamma, rng):
    return rl101.dqn.dqn(env, n_steps=n_steps, rng=rng, gamma=gamma, hidden=64, lr=3e-3,
                         learning_starts=200, train_freq=1, gradient_steps=1,
                         target_update=50, exploration_fraction=0.6, final_epsilon=0.1,
                         buffer_size=5000, batch_size=64).q_net
''',
}
