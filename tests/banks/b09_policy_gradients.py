"""Typical wrong answers to the chapter 9 exercises (course/source/09-policy-gradients).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. ``CORRECT`` entries are right answers written
differently from the solution (full marks). Besides the classic policy-gradient slips (the naive
softmax that overflows, the eligibility vector without the policy's mean, a missing gamma^t, the
whole return instead of the return-to-go, a baseline that is not detached, the loss's sign),
the decks' own two are here: the Aguzzi deck's loop that accumulates G forwards, and the SCOOL
deck's entropy term added (+lambda H) where it must be subtracted.
"""

ASSIGNMENT = "09-policy-gradients"

#: solution grade_id -> the function, class or variable that the cell defines
FUNCTIONS = {
    "log_softmax": "log_softmax",
    "grad_log_pi": "grad_log_pi",
    "reinforce_update": "reinforce_update",
    "mc_gradient": "mc_gradient",
    "reinforce_loss": "reinforce_loss",
    "train_corridor": "train_corridor",
    "answer_entropy": "answer_entropy",
}


def _log_softmax(body: str) -> str:
    return f'''def log_softmax(h):
    h = np.asarray(h, dtype=float)
{body}
'''


def _grad(body: str) -> str:
    return f'''def grad_log_pi(theta, phi, a):
    phi = np.asarray(phi, dtype=float)
    h = phi @ np.asarray(theta, dtype=float)
    p = np.exp(h - h.max())
    p /= p.sum()
    return {body}
'''


def _update(returns: str = '''    G = np.zeros(T)
    g = 0.0
    for t in reversed(range(T)):
        g = rewards[t] + gamma * g
        G[t] = g''', weights: str = "gamma ** np.arange(T) * G") -> str:
    return f'''def reinforce_update(theta, elig, rewards, alpha, gamma):
    rewards = np.asarray(rewards, dtype=float)
    T = len(rewards)
{returns}
    weights = {weights}
    return np.asarray(theta, dtype=float) + alpha * weights @ np.asarray(elig).reshape(T, -1)
'''


def _mc(choose_a: str = "rng.choice(A, p=p)", term: str = "mdp.gamma ** t * (g - baseline)",
        backwards: bool = True) -> str:
    loop = ("for t in reversed(range(len(rewards))):" if backwards
            else "for t in range(len(rewards)):")
    return f'''def mc_gradient(mdp, theta, phi, n_episodes, baseline, rng):
    S, A, d = phi.shape
    out = np.zeros((n_episodes, d))
    for k in range(n_episodes):
        x = rng.choice(S, p=mdp.initial)
        eligs, rewards = [], []
        while not mdp.terminal[x]:
            h = phi[x] @ theta
            p = np.exp(h - h.max())
            p /= p.sum()
            a = {choose_a}
            x2 = rng.choice(S, p=mdp.P[x, a])
            eligs.append(phi[x, a] - p @ phi[x])
            rewards.append(mdp.R[x, a, x2])
            x = x2
        g = 0.0
        {loop}
            g = rewards[t] + mdp.gamma * g
            out[k] += {term} * eligs[t]
    return out
'''


def _loss(adv: str = "returns.to(logits.dtype) - baseline.detach().to(logits.dtype)",
          total: str = "(-disc * adv * logp - beta * H).mean()",
          disc: str = "gamma ** torch.arange(T, dtype=logits.dtype)",
          logp_all: str = "torch.log_softmax(logits, dim=-1)") -> str:
    return f'''def reinforce_loss(logits, actions, returns, baseline, gamma, beta):
    logp_all = {logp_all}
    logp = logp_all.gather(1, actions.long().view(-1, 1)).squeeze(1)
    H = -(logp_all.exp() * logp_all).sum(dim=-1)
    T = logits.shape[0]
    disc = {disc}
    adv = {adv}
    return {total}
'''


def _corridor(update: str = "theta = theta + alpha * delta * eligs[t]",
              act: str = "1 if rng.random() < pi[1] else 0",
              returns: str = "np.cumsum(rewards[::-1])[::-1]",
              w_update: str = "w += alpha_w * delta") -> str:
    return f'''def train_corridor(env, n_episodes, rng):
    phi = corridor.CORRIDOR_FEATURES
    theta, w = np.zeros(2), 0.0
    alpha, alpha_w = 2.0 ** -9, 2.0 ** -6
    p_right = np.zeros(n_episodes)
    for k in range(n_episodes):
        env.reset(seed=int(rng.integers(2**31))) if k == 0 else env.reset()
        h = phi @ theta
        pi = np.exp(h - h.max())
        pi /= pi.sum()
        eligs, rewards = [], []
        done = False
        while not done:
            a = {act}
            _, r, terminated, truncated, _ = env.step(a)
            eligs.append(phi[a] - pi @ phi)
            rewards.append(r)
            done = terminated or truncated
        G = {returns}
        for t in range(len(rewards)):
            delta = G[t] - w
            {w_update}
            {update}
        h = phi @ theta
        p_right[k] = np.exp(h[1] - np.logaddexp(h[0], h[1]))
    return p_right
'''


_FORWARD = '''    G = np.zeros(T)
    g = 0.0
    for t in range(T):                      # the Aguzzi deck's loop: forwards
        g = rewards[t] + gamma * g
        G[t] = g'''

WRONG = [
    # -- log_softmax ------------------------------------------------------------------------
    ("log_softmax", "the naive formula (overflows at 1000)",
     _log_softmax("    return np.log(np.exp(h) / np.exp(h).sum(axis=-1, keepdims=True))")),
    ("log_softmax", "the max subtracted in the exponent only",
     _log_softmax("    m = h.max(axis=-1, keepdims=True)\n"
                  "    return h - np.log(np.exp(h - m).sum(axis=-1, keepdims=True))")),
    ("log_softmax", "normalised over the whole array, not each row",
     _log_softmax("    m = h.max()\n    z = h - m\n    return z - np.log(np.exp(z).sum())")),
    ("log_softmax", "the softmax itself, not its log",
     _log_softmax("    z = h - h.max(axis=-1, keepdims=True)\n"
                  "    return np.exp(z) / np.exp(z).sum(axis=-1, keepdims=True)")),
    # -- grad_log_pi ------------------------------------------------------------------------
    ("grad_log_pi", "phi(x, a) alone (no mean subtracted)", _grad("phi[a]")),
    ("grad_log_pi", "the sign reversed", _grad("p @ phi - phi[a]")),
    ("grad_log_pi", "the uniform average instead of the policy's", _grad("phi[a] - phi.mean(axis=0)")),
    ("grad_log_pi", "grad pi instead of grad log pi (times pi(a))", _grad("p[a] * (phi[a] - p @ phi)")),
    ("grad_log_pi", "softmax without subtracting the max (overflows for large preferences)",
     '''def grad_log_pi(theta, phi, a):
    phi = np.asarray(phi, dtype=float)
    p = np.exp(phi @ np.asarray(theta, dtype=float))
    p /= p.sum()
    return phi[a] - p @ phi
'''),
    # -- reinforce_update -------------------------------------------------------------------
    ("reinforce_update", "G accumulated forwards (the Aguzzi deck's loop)", _update(_FORWARD)),
    ("reinforce_update", "no gamma^t in the update", _update(weights="G")),
    ("reinforce_update", "the whole return zeta_0 at every step",
     _update(weights="gamma ** np.arange(T) * G[0]")),
    ("reinforce_update", "gradient descent (minus sign)",
     _update(weights="-(gamma ** np.arange(T) * G)")),
    # -- mc_gradient ------------------------------------------------------------------------
    ("mc_gradient", "no gamma^t (biased when gamma < 1)", _mc(term="(g - baseline)")),
    ("mc_gradient", "G accumulated forwards", _mc(backwards=False)),
    ("mc_gradient", "baseline ignored", _mc(term="mdp.gamma ** t * g")),
    ("mc_gradient", "the expected reward r(x, a) instead of the sampled one (unbiased, wrong)",
     _mc().replace("rewards.append(mdp.R[x, a, x2])", "rewards.append(mdp.P[x, a] @ mdp.R[x, a])")),
    ("mc_gradient", "the whole return at every step, no gamma^t (unbiased, wrong)",
     _mc().replace("        g = 0.0\n", "        G0 = sum(mdp.gamma ** j * rj for j, rj in enumerate(rewards))\n"
                   "        g = 0.0\n").replace("out[k] += mdp.gamma ** t * (g - baseline) * eligs[t]",
                                              "out[k] += (G0 - baseline) * eligs[t]")),
    ("mc_gradient", "softmax without subtracting the max (nan for large preferences)",
     _mc().replace("p = np.exp(h - h.max())", "p = np.exp(h)")),
    ("mc_gradient", "global np.random for the actions",
     _mc(choose_a="np.random.choice(A, p=p)")),
    # -- reinforce_loss ---------------------------------------------------------------------
    ("reinforce_loss", "+beta H (the SCOOL deck's sign)",
     _loss(total="(-disc * adv * logp + beta * H).mean()")),
    ("reinforce_loss", "baseline not detached",
     _loss(adv="returns.to(logits.dtype) - baseline.to(logits.dtype)")),
    ("reinforce_loss", "no gamma^t", _loss(disc="torch.ones(T, dtype=logits.dtype)")),
    ("reinforce_loss", "the sign of the policy term (ascent written as descent)",
     _loss(total="(disc * adv * logp - beta * H).mean()")),
    ("reinforce_loss", "log of softmax (overflows, -inf at logits +-1000)",
     _loss(logp_all="torch.log(torch.softmax(logits, dim=-1) + 0.0)")),
    # -- train_corridor ---------------------------------------------------------------------
    ("train_corridor", "gradient descent (minus sign)",
     _corridor(update="theta = theta - alpha * delta * eligs[t]")),
    ("train_corridor", "global np.random for the actions",
     _corridor(act="1 if np.random.random() < pi[1] else 0")),
    ("train_corridor", "returns accumulated forwards (the past rewards)",
     _corridor(returns="np.cumsum(rewards)")),
    # -- answer_entropy ---------------------------------------------------------------------
    ("answer_entropy", "raises the entropy (the deck's intent)", 'answer_entropy = "a"\n'),
    ("answer_entropy", "H independent of theta", 'answer_entropy = "c"\n'),
    ("answer_entropy", "a rescaling", 'answer_entropy = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("log_softmax", "scipy's logsumexp", '''from scipy.special import logsumexp
def log_softmax(h):
    h = np.asarray(h, dtype=float)
    return h - logsumexp(h, axis=-1, keepdims=True)
'''),
    ("grad_log_pi", "one-hot minus pi, times phi", '''def grad_log_pi(theta, phi, a):
    h = phi @ theta
    pi = np.exp(h - np.logaddexp.reduce(h))
    onehot = np.eye(len(h))[a]
    return (onehot - pi) @ phi
'''),
    ("reinforce_update", "a double loop, theta copied", '''def reinforce_update(theta, elig, rewards, alpha, gamma):
    theta = np.array(theta, dtype=float)
    T = len(rewards)
    for t in range(T):
        zeta = sum(gamma ** (j - t) * rewards[j] for j in range(t, T))
        theta += alpha * gamma ** t * zeta * np.asarray(elig[t], dtype=float)
    return theta
'''),
    ("reinforce_loss", "torch.distributions.Categorical", '''def reinforce_loss(logits, actions, returns, baseline, gamma, beta):
    dist = torch.distributions.Categorical(logits=logits)
    T = len(actions)
    disc = torch.tensor([gamma ** t for t in range(T)], dtype=logits.dtype)
    adv = (returns - baseline.detach()).to(logits.dtype)
    return -(disc * adv * dist.log_prob(actions)).mean() - beta * dist.entropy().mean()
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("G accumulated forwards (the Aguzzi deck's loop)",
     ["the return-to-go is accumulated backwards"], []),
    ("+beta H (the SCOOL deck's sign)", ["the entropy bonus is subtracted"], []),
    ("baseline not detached", ["detach it"], []),
    ("raises the entropy (the deck's intent)",
     ["answer_entropy = 'a' is not the right choice"], ["The right choice"]),
    # every hint of the test cells, fed its mistake
    ("the max subtracted in the exponent only", ["subtract max(h) before exponentiating"], []),
    ("normalised over the whole array, not each row",
     ["normalise each row (the last axis) on its own"], []),
    ("phi(x, a) alone (no mean subtracted)", ["subtract the policy's average of the features"],
     []),
    ("the sign reversed", ["the features of the action taken minus their average"], []),
    ("the whole return zeta_0 at every step", ["use the return-to-go zeta_t"], []),
    ("no gamma^t (biased when gamma < 1)", ["Is each step weighted by gamma^t"], []),
    ("no gamma^t in the update", ["each step's term is weighted by gamma^t"], []),
    ("baseline ignored", ["Is (zeta_t - b) used at every step?"], []),
    ("softmax without subtracting the max (nan for large preferences)",
     ["preferences up to 3000"], []),
    ("global np.random for the actions", ["all the randomness must come from rng"], []),
    ("log of softmax (overflows, -inf at logits +-1000)",
     ["use log_softmax, not log(softmax)"], []),
    ("returns accumulated forwards (the past rewards)",
     ["Is delta the return-to-go minus w"], []),
    ("H independent of theta", ["answer_entropy = 'c' is not the right choice"],
     ["The right choice"]),
    ("a rescaling", ["answer_entropy = 'd' is not the right choice"], ["The right choice"]),
]

DELEGATE = {
    "log_softmax": '''import rl101.pg
def log_softmax(h):
    return rl101.pg.log_softmax(h)
''',
    "grad_log_pi": '''from rl101.pg import grad_log_softmax_linear
def grad_log_pi(theta, phi, a):
    return grad_log_softmax_linear(theta, phi, a)
''',
    "reinforce_update": '''import rl101.pg
def reinforce_update(theta, elig, rewards, alpha, gamma):
    G = rl101.pg.returns_to_go(rewards, gamma)
    return theta + alpha * (gamma ** np.arange(len(G)) * G) @ elig
''',
    "mc_gradient": '''import rl101.pg
def mc_gradient(mdp, theta, phi, n_episodes, baseline, rng):
    g = rl101.pg.exact_gradient(mdp, theta, phi)
    return g + 0.0 * rng.normal(size=(n_episodes, len(g)))
''',
    "reinforce_loss": '''import rl101.pg
def reinforce_loss(logits, actions, returns, baseline, gamma, beta):
    return rl101.pg.reinforce_loss(logits, actions, returns, baseline=baseline, gamma=gamma,
                                   beta=beta)
''',
    "train_corridor": '''import rl101.pg
def train_corridor(env, n_episodes, rng):
    run = rl101.pg.reinforce_linear(env, corridor.CORRIDOR_FEATURES, n_episodes=n_episodes,
                                    rng=rng, alpha=2**-9, baseline_alpha=2**-6)
    return rl101.pg.softmax(run.theta[1:] @ corridor.CORRIDOR_FEATURES.T)[:, 1]
''',
}
