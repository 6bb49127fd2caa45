"""Typical wrong answers to the chapter 10 exercises (course/source/10-actor-critic).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. ``CORRECT`` entries are right answers written
differently (they must get full marks). The slips: bootstrapping through termination, no
bootstrap at a truncation (done used as terminated), not resetting at episode ends, n-step sums
off by one, GAE decaying by gamma alone or accumulated forwards, the advantage not detached in
the actor-critic loss, the critic's value detached, clipping the wrong side (max instead of
min), clipping the advantage, the ratio upside down, no minus sign.
"""

ASSIGNMENT = "10-actor-critic"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "td_errors": "td_errors",
    "n_step_returns": "n_step_returns",
    "gae": "gae",
    "actor_critic_loss": "actor_critic_loss",
    "ppo_clip_loss": "ppo_clip_loss",
    "answer_policy": "answer_policy",
}


def _td(body: str) -> str:
    return f'''def td_errors(reward, value, next_value, terminated, gamma):
    reward, value, next_value = (np.asarray(a, dtype=float) for a in (reward, value, next_value))
    terminated = np.asarray(terminated, dtype=float)
    return {body}
'''


def _nstep(stop: str = "done[j] or j == t + n - 1 or j == T - 1",
           mask: str = "(1.0 - terminated[j])", horizon: str = "min(t + n, T)") -> str:
    return f'''def n_step_returns(reward, next_value, terminated, done, gamma, n):
    reward, next_value = np.asarray(reward, dtype=float), np.asarray(next_value, dtype=float)
    terminated, done = np.asarray(terminated, dtype=float), np.asarray(done, dtype=float)
    T = len(reward)
    G = np.zeros(T)
    for t in range(T):
        total, discount = 0.0, 1.0
        for j in range(t, {horizon}):
            total += discount * reward[j]
            discount *= gamma
            if {stop}:
                total += discount * {mask} * next_value[j]
                break
        G[t] = total
    return G
'''


def _gae(delta: str = "reward + gamma * (1.0 - terminated) * next_value - value",
         step: str = "delta[t] + gamma * lam * (1.0 - done[t]) * running",
         order: str = "reversed(range(len(delta)))") -> str:
    return f'''def gae(reward, value, next_value, terminated, done, gamma, lam):
    reward, value, next_value = (np.asarray(a, dtype=float) for a in (reward, value, next_value))
    terminated, done = np.asarray(terminated, dtype=float), np.asarray(done, dtype=float)
    delta = {delta}
    A = np.zeros(len(delta))
    running = 0.0
    for t in {order}:
        running = {step}
        A[t] = running
    return A
'''


def _acl(advantage: str = "(target - value).detach()",
         actor: str = "-(advantage * log_prob).mean()",
         critic: str = "((target - value) ** 2).mean()") -> str:
    return f'''def actor_critic_loss(log_prob, value, target, value_coef):
    target = torch.as_tensor(target, dtype=value.dtype)
    advantage = {advantage}
    return {actor} + value_coef * {critic}
'''


def _ppo(ratio: str = "torch.exp(log_prob - old_log_prob)",
         clipped: str = "torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantage",
         combine: str = "-torch.min(unclipped, clipped).mean()") -> str:
    return f'''def ppo_clip_loss(log_prob, old_log_prob, advantage, clip):
    ratio = {ratio}
    unclipped = ratio * advantage
    clipped = {clipped}
    return {combine}
'''


WRONG = [
    # -- td_errors --------------------------------------------------------------------------
    ("td_errors", "bootstraps through termination (no mask)",
     _td("reward + gamma * next_value - value")),
    ("td_errors", "gamma on the reward too",
     _td("gamma * (reward + (1.0 - terminated) * next_value) - value")),
    ("td_errors", "sign flipped (V minus target)",
     _td("value - reward - gamma * (1.0 - terminated) * next_value")),
    ("td_errors", "mask inverted", _td("reward + gamma * terminated * next_value - value")),
    # -- n_step_returns ---------------------------------------------------------------------
    ("n_step_returns", "not resetting at episode ends (the sum runs into the next episode)",
     _nstep(stop="j == t + n - 1 or j == T - 1")),
    ("n_step_returns", "no bootstrap at a truncation (done used as terminated)",
     _nstep(mask="(1.0 - done[j])")),
    ("n_step_returns", "bootstraps through termination", _nstep(mask="1.0")),
    ("n_step_returns", "one step too many (n + 1 rewards)",
     _nstep(stop="done[j] or j == t + n or j == T - 1", horizon="min(t + n + 1, T)")),
    # -- gae --------------------------------------------------------------------------------
    ("gae", "not resetting at episode ends",
     _gae(step="delta[t] + gamma * lam * running")),
    ("gae", "bootstrapping through termination",
     _gae(delta="reward + gamma * next_value - value")),
    ("gae", "no bootstrap at a truncation (done used as terminated)",
     _gae(delta="reward + gamma * (1.0 - done) * next_value - value")),
    ("gae", "decays by gamma alone (lambda ignored)",
     _gae(step="delta[t] + gamma * (1.0 - done[t]) * running")),
    ("gae", "accumulated forwards instead of backwards",
     _gae(order="range(len(delta))", step="delta[t] + gamma * lam * (1.0 - done[t]) * running")),
    # -- actor_critic_loss ------------------------------------------------------------------
    ("actor_critic_loss", "advantage not detached (the actor's term moves the critic)",
     _acl(advantage="target - value")),
    ("actor_critic_loss", "the critic's value detached in its own loss (the critic never learns)",
     _acl(critic="((target - value.detach()) ** 2).mean()")),
    ("actor_critic_loss", "the actor's sign flipped (+A log pi)",
     _acl(actor="(advantage * log_prob).mean()")),
    ("actor_critic_loss", "sum instead of mean", _acl(actor="-(advantage * log_prob).sum()",
                                                      critic="((target - value) ** 2).sum()")),
    # -- ppo_clip_loss ----------------------------------------------------------------------
    ("ppo_clip_loss", "clipping the wrong side (max instead of min)",
     _ppo(combine="-torch.max(unclipped, clipped).mean()")),
    ("ppo_clip_loss", "the advantage clipped instead of the ratio",
     _ppo(clipped="ratio * torch.clamp(advantage, -clip, clip)")),
    ("ppo_clip_loss", "the ratio upside down (old / new)",
     _ppo(ratio="torch.exp(old_log_prob - log_prob)")),
    ("ppo_clip_loss", "no clip at all (the unclipped surrogate)",
     _ppo(combine="-unclipped.mean()")),
    ("ppo_clip_loss", "the objective, not the loss (no minus sign)",
     _ppo(combine="torch.min(unclipped, clipped).mean()")),
    # -- answer_policy ----------------------------------------------------------------------
    ("answer_policy", "PPO off-policy because of its ratio", 'answer_policy = "b"\n'),
    ("answer_policy", "off-policy means model-based", 'answer_policy = "c"\n'),
    ("answer_policy", "off-policy means exploring", 'answer_policy = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("td_errors", "np.where instead of the mask product",
     _td("reward - value + np.where(terminated > 0, 0.0, gamma * next_value)")),
    ("gae", "the forward sum of (gamma lam)^k delta_{t+k} within the episode", '''def gae(reward, value, next_value, terminated, done, gamma, lam):
    reward, value, next_value = (np.asarray(a, dtype=float) for a in (reward, value, next_value))
    terminated, done = np.asarray(terminated, dtype=float), np.asarray(done, dtype=float)
    delta = reward + gamma * (1.0 - terminated) * next_value - value
    T = len(delta)
    A = np.zeros(T)
    for t in range(T):
        w = 1.0
        for j in range(t, T):
            A[t] += w * delta[j]
            if done[j]:
                break
            w *= gamma * lam
    return A
'''),
    ("ppo_clip_loss", "torch.where on the sign of the advantage", '''def ppo_clip_loss(log_prob, old_log_prob, advantage, clip):
    ratio = torch.exp(log_prob - old_log_prob)
    bound = torch.where(advantage >= 0, torch.clamp(ratio, max=1.0 + clip),
                        torch.clamp(ratio, min=1.0 - clip))
    return -(bound * advantage).mean()
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("not resetting at episode ends", ["the sum must be cut at the end of each episode"], []),
    ("advantage not detached (the actor's term moves the critic)",
     ["detach the advantage"], []),
    ("clipping the wrong side (max instead of min)", ["not the max"], []),
    ("off-policy means exploring", ["answer_policy = 'd' is not the right choice"],
     ["The right choice"]),
]

DELEGATE = {
    "td_errors": '''import rl101.ac
def td_errors(reward, value, next_value, terminated, gamma):
    return rl101.ac.td_errors(reward, value, next_value, terminated, gamma=gamma)
''',
    "n_step_returns": '''from rl101.ac import n_step_returns as _n
def n_step_returns(reward, next_value, terminated, done, gamma, n):
    return _n(reward, next_value, terminated, done, gamma=gamma, n=n)
''',
    "gae": '''import rl101.ac
def gae(reward, value, next_value, terminated, done, gamma, lam):
    return rl101.ac.gae(reward, value, next_value, terminated, done, gamma=gamma, lam=lam)
''',
    "actor_critic_loss": '''import rl101.ac as _ac
def actor_critic_loss(log_prob, value, target, value_coef):
    return _ac.actor_critic_loss(log_prob, value, target, value_coef=value_coef)
''',
    "ppo_clip_loss": '''import rl101.ac
def ppo_clip_loss(log_prob, old_log_prob, advantage, clip):
    return rl101.ac.ppo_clip_loss(log_prob, old_log_prob, advantage, clip=clip)
''',
}
