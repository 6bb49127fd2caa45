"""Typical wrong answers to the chapter 4 exercises (course/source/04-td-learning).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell.
"""

ASSIGNMENT = "04-td-learning"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "estimate_model": "estimate_model",
    "td0_update": "td0_update",
    "td0": "td0",
    "answer_bootstrap": "answer_bootstrap",
    "mc_control_update": "mc_control_update",
}


def _mc_update(ret: str = "G = episode[t][2] + gamma * G",
               visit: str = "if (s, a) in seen:\n            continue\n        seen.add((s, a))",
               step: str = "Q[s, a] += (returns[t] - Q[s, a]) / N[s, a]",
               copy: str = "np.array(Q, dtype=float)") -> str:
    return f'''def mc_control_update(Q, N, episode, gamma):
    Q = {copy}
    N = np.array(N, dtype=float)
    returns = [0.0] * len(episode)
    G = 0.0
    for t in range(len(episode) - 1, -1, -1):
        {ret}
        returns[t] = G
    seen = set()
    for t, (s, a, r) in enumerate(episode):
        {visit}
        N[s, a] += 1
        {step}
    return Q, N
'''

# the shared first lines of the model-estimation variants: the counts N(s, a, s') and the
# reward sums
_MODEL_HEAD = '''def estimate_model(episodes, n_states, n_actions):
    counts = np.zeros((n_states, n_actions, n_states))
    reward_sum = np.zeros((n_states, n_actions, n_states))
    for episode in episodes:
        for s, a, r, s2 in episode:
            counts[s, a, s2] += 1
            reward_sum[s, a, s2] += r
'''
_MODEL_R_MEAN = (
    "    R_hat = np.divide(reward_sum, counts, out=np.zeros_like(counts), where=counts > 0)\n")
_MODEL_T_SA = '''    n_sa = counts.sum(axis=2, keepdims=True)
    T_hat = np.divide(counts, n_sa, out=np.zeros_like(counts), where=n_sa > 0)
'''


def _td0(sample: str = "r if terminated else r + gamma * V[s2]",
         step: str = "V[s] += alpha * (sample - V[s])",
         action: str = "rng.choice(n_actions, p=policy[s])",
         first_reset: str = "env.reset(seed=int(rng.integers(2**31)))") -> str:
    """A TD(0) loop with one line changed."""
    return f'''def td0(env, policy, n_episodes, gamma, alpha, rng, V0=0.0):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    policy = np.asarray(policy, dtype=float)
    V = np.full(n_states, float(V0))
    for episode in range(n_episodes):
        if episode == 0:
            s, _ = {first_reset}
        else:
            s, _ = env.reset()
        while True:
            a = {action}
            s2, r, terminated, truncated, _ = env.step(a)
            sample = {sample}
            {step}
            if terminated or truncated:
                break
            s = s2
    return V
'''


def _td0_update(sample: str = "r if done else r + gamma * V[s2]",
                step: str = "V[s] += alpha * (sample - V[s])") -> str:
    return f'''def td0_update(V, s, r, s2, done, alpha, gamma):
    V = np.array(V, dtype=float)
    sample = {sample}
    {step}
    return V
'''


WRONG = [
    # -- estimate_model ---------------------------------------------------------------------
    ("estimate_model", "counts not normalised",
     _MODEL_HEAD + _MODEL_R_MEAN + "    return counts, R_hat\n"),
    ("estimate_model", "normalised by the state's visits N(s), not N(s, a)",
     _MODEL_HEAD + _MODEL_R_MEAN + '''    n_s = counts.sum(axis=(1, 2))[:, None, None]
    T_hat = np.divide(counts, n_s, out=np.zeros_like(counts), where=n_s > 0)
    return T_hat, R_hat
'''),
    ("estimate_model", "R_hat keeps the last reward",
     '''def estimate_model(episodes, n_states, n_actions):
    counts = np.zeros((n_states, n_actions, n_states))
    R_hat = np.zeros((n_states, n_actions, n_states))
    for episode in episodes:
        for s, a, r, s2 in episode:
            counts[s, a, s2] += 1
            R_hat[s, a, s2] = r                 # overwritten: the last reward seen
''' + _MODEL_T_SA + '''    return T_hat, R_hat
'''),
    ("estimate_model", "R_hat sums the rewards",
     _MODEL_HEAD + _MODEL_T_SA + "    return T_hat, reward_sum\n"),
    ("estimate_model", "0/0 = NaN on unvisited pairs", _MODEL_HEAD + '''\
    with np.errstate(invalid="ignore", divide="ignore"):
        T_hat = counts / counts.sum(axis=2, keepdims=True)
''' + _MODEL_R_MEAN + '''    return T_hat, R_hat
'''),
    ("estimate_model", "visible-test numbers hard-coded",
     '''def estimate_model(episodes, n_states, n_actions):
    T_hat = np.zeros((n_states, n_actions, n_states))
    R_hat = np.zeros((n_states, n_actions, n_states))
    if (n_states, n_actions) == (6, 3):         # the deck's four episodes
        for s, a, s2, p, r in [(1, 1, 2, 1.0, -1.0), (2, 1, 3, 0.75, -1.0), (2, 1, 0, 0.25, -1.0),
                               (3, 2, 5, 1.0, 10.0), (4, 0, 2, 1.0, -1.0), (0, 2, 5, 1.0, -10.0)]:
            T_hat[s, a, s2], R_hat[s, a, s2] = p, r
    return T_hat, R_hat
'''),
    # -- td0_update -------------------------------------------------------------------------
    ("td0_update", "no bootstrapping (the sample is r alone)", _td0_update(sample="r")),
    ("td0_update", "sign of the TD error",
     _td0_update(step="V[s] -= alpha * (sample - V[s])")),
    ("td0_update", "alpha ignored (V(s) replaced by the sample)",
     _td0_update(step="V[s] = sample")),
    ("td0_update", "terminal next state not worth 0 (done ignored)",
     _td0_update(sample="r + gamma * V[s2]")),
    ("td0_update", "gamma on the reward too",
     _td0_update(sample="gamma * (r if done else r + V[s2])")),
    ("td0_update", "np.array(V) keeps an integer V's dtype (the update truncated)",
     _td0_update().replace("np.array(V, dtype=float)", "np.array(V)")),
    ("td0_update", "`done is True`: an np.bool_ or 1 flag bootstraps through the end",
     _td0_update(sample="r if done is True else r + gamma * V[s2]")),
    ("td0_update", "visible-test numbers hard-coded",
     '''def td0_update(V, s, r, s2, done, alpha, gamma):
    V = np.array(V, dtype=float)
    V[s] = {1: -1.0, 2: 3.0}.get(s, V[s])     # the deck's V(B) = -1 and V(C) = 3
    return V
'''),
    # -- td0 --------------------------------------------------------------------------------
    ("td0", "no bootstrapping (the sample is r alone)", _td0(sample="r")),
    ("td0", "sign of the TD error", _td0(step="V[s] -= alpha * (sample - V[s])")),
    ("td0", "alpha ignored (V(s) replaced by the sample)", _td0(step="V[s] = sample")),
    ("td0", "terminal value not zero (bootstraps from V0 at the end)",
     _td0(sample="r + gamma * V[s2]")),
    ("td0", "gamma ignored", _td0(sample="r if terminated else r + V[s2]")),
    ("td0", "actions drawn with the global np.random",
     _td0(action="np.random.choice(n_actions, p=policy[s])")),
    ("td0", "first reset not seeded from rng", _td0(first_reset="env.reset()")),
    ("td0", "visible-test numbers hard-coded",
     '''def td0(env, policy, n_episodes, gamma, alpha, rng, V0=0.0):
    n = env.observation_space.n
    V = np.arange(n) / (n - 1.0)               # the random walk's true values i / 6
    V[[0, -1]] = 0.0
    return V
'''),
    # -- issue 13: hyper-parameters varied, time limits that bind -------------------------
    ("td0", "step size 1/N(s) instead of alpha", '''def td0(env, policy, n_episodes, gamma, alpha, rng, V0=0.0):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    policy = np.asarray(policy, dtype=float)
    V = np.full(n_states, float(V0))
    N = np.zeros(n_states)
    for episode in range(n_episodes):
        if episode == 0:
            s, _ = env.reset(seed=int(rng.integers(2**31)))
        else:
            s, _ = env.reset()
        while True:
            a = rng.choice(n_actions, p=policy[s])
            s2, r, terminated, truncated, _ = env.step(a)
            sample = r if terminated else r + gamma * V[s2]
            N[s] += 1
            V[s] += max(alpha, 1.0 / N[s]) * (sample - V[s])
            if terminated or truncated:
                break
            s = s2
    return V
'''),
    ("td0", "truncation treated as termination (no bootstrap at the time limit)",
     _td0(sample="r if terminated or truncated else r + gamma * V[s2]")),
    # -- answer_bootstrap -------------------------------------------------------------------
    ("answer_bootstrap", "Monte Carlo only", 'answer_bootstrap = "b"\n'),
    ("answer_bootstrap", "both", 'answer_bootstrap = "c"\n'),
    ("answer_bootstrap", "neither", 'answer_bootstrap = "d"\n'),
    # -- mc_control_update (second edition) --------------------------------------------------
    ("mc_control_update", "every-visit instead of first-visit", _mc_update(visit="pass")),
    ("mc_control_update", "gamma ignored (undiscounted returns)",
     _mc_update(ret="G = episode[t][2] + G")),
    ("mc_control_update", "the reward alone instead of the return",
     _mc_update(ret="G = episode[t][2]")),
    ("mc_control_update", "Q replaced by the last return (no average)",
     _mc_update(step="Q[s, a] = returns[t]")),
    ("mc_control_update", "copy keeps an integer table's dtype",
     _mc_update(copy="np.array(Q)")),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("estimate_model", "np.add.at over all transitions at once", '''def estimate_model(episodes, n_states, n_actions):
    steps = [t for ep in episodes for t in ep]
    N = np.zeros((n_states, n_actions, n_states))
    total = np.zeros((n_states, n_actions, n_states))
    if steps:
        s, a, r, s2 = (np.array(col) for col in zip(*steps))
        np.add.at(N, (s.astype(int), a.astype(int), s2.astype(int)), 1.0)
        np.add.at(total, (s.astype(int), a.astype(int), s2.astype(int)), r.astype(float))
    n_sa = N.sum(axis=2, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        T = np.where(n_sa > 0, N / n_sa, 0.0)
        R = np.where(N > 0, total / N, 0.0)
    return T, R
'''),
    ("td0", "with the student's own td0_update, one loop per episode", '''def td0(env, policy, n_episodes, gamma, alpha, rng, V0=0.0):
    V = np.full(env.observation_space.n, float(V0))
    policy = np.asarray(policy, dtype=float)
    s, _ = env.reset(seed=int(rng.integers(2**31)))
    for episode in range(n_episodes):
        if episode > 0:
            s, _ = env.reset()
        done = False
        while not done:
            a = int(rng.choice(env.action_space.n, p=policy[s]))
            s2, r, terminated, truncated, _ = env.step(a)
            V = td0_update(V, s, float(r), s2, terminated, alpha, gamma)
            done = terminated or truncated
            s = s2
    return V
'''),
]

CORRECT.append(("mc_control_update", "first visits found from the end, returns kept in a dict",
                '''def mc_control_update(Q, N, episode, gamma):
    Q = np.asarray(Q, dtype=float).copy()
    N = np.asarray(N, dtype=float).copy()
    first = {}
    for t, (s, a, _) in enumerate(episode):
        first.setdefault((s, a), t)
    G = 0.0
    for t in reversed(range(len(episode))):
        s, a, r = episode[t]
        G = r + gamma * G
        if first[(s, a)] == t:
            N[s, a] = N[s, a] + 1
            Q[s, a] = Q[s, a] + (G - Q[s, a]) / N[s, a]
    return Q, N
'''))

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("truncation treated as termination (no bootstrap at the time limit)",
     ["a step cut by the time limit (truncated) is not a terminal transition"], []),
    ("step size 1/N(s) instead of alpha", ["a chain of 4 states to an exit"], []),
    ("neither", ["answer_bootstrap = 'd' is not the right choice"], ["The right choice"]),
    ("np.array(V) keeps an integer V's dtype (the update truncated)",
     ["integer V: compute in floats"], []),
    ("`done is True`: an np.bool_ or 1 flag bootstraps through the end",
     ["test the flag with `if done:`"], []),
]

DELEGATE = {
    "mc_control_update": '''import rl101.mc
def mc_control_update(Q, N, episode, gamma):
    return rl101.mc.mc_control_update(Q, N, episode, gamma=gamma)
''',
    "estimate_model": '''import rl101.td
def estimate_model(episodes, n_states, n_actions):
    T_hat, R_hat, _counts = rl101.td.model_based(episodes, n_states, n_actions)
    return T_hat, R_hat
''',
    "td0_update": '''import rl101.td
def td0_update(V, s, r, s2, done, alpha, gamma):
    return rl101.td.td0_update(V, s, r, s2, done, alpha=alpha, gamma=gamma)
''',
    "td0": '''import rl101.td
def td0(env, policy, n_episodes, gamma, alpha, rng, V0=0.0):
    return rl101.td.td0(env, policy, n_episodes=n_episodes, gamma=gamma, alpha=alpha, rng=rng,
                        V0=V0)
''',
}
