"""Typical wrong answers to the chapter 10 exercises (course/source/10-actor-critic).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. ``CORRECT`` entries are right answers written
differently (they must get full marks). The slips: bootstrapping through termination, no
bootstrap at a truncation (done used as terminated), not resetting at episode ends, n-step sums
off by one, GAE decaying by gamma alone or accumulated forwards, the advantage not detached in
the actor-critic loss, the critic's value detached, clipping the wrong side (max instead of
min), clipping the advantage, the ratio upside down, no minus sign; and the input types: integer
rewards truncated by ``np.zeros_like(reward)``, the caller's arrays changed in place, ``-flag + 1``
(numpy refuses ``-`` on booleans), the ratio as ``exp(log_prob) / exp(old_log_prob)`` (0 / 0 at
log-probabilities near -1000).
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
    ("td_errors", "no bootstrap at the rollout's last step (a cut taken for a termination)",
     _td("reward + gamma * (1.0 - terminated) * np.r_[next_value[:-1], 0.0] - value")),
    ("td_errors", "np.zeros_like(reward) for delta: integer rewards truncated", '''def td_errors(reward, value, next_value, terminated, gamma):
    reward = np.asarray(reward)
    value, next_value = np.asarray(value, dtype=float), np.asarray(next_value, dtype=float)
    terminated = np.asarray(terminated, dtype=float)
    delta = np.zeros_like(reward)
    delta[:] = reward + gamma * (1.0 - terminated) * next_value - value
    return delta
'''),
    ("td_errors", "adds into the caller's reward array in place (delta += ...)", '''def td_errors(reward, value, next_value, terminated, gamma):
    delta = np.asarray(reward, dtype=float)
    delta += gamma * (1.0 - np.asarray(terminated, dtype=float)) * np.asarray(next_value, dtype=float)
    delta -= np.asarray(value, dtype=float)
    return delta
'''),
    ("td_errors", "`-terminated + 1` as the mask: numpy refuses - on booleans", '''def td_errors(reward, value, next_value, terminated, gamma):
    reward, value, next_value = (np.asarray(a, dtype=float) for a in (reward, value, next_value))
    not_terminal = -np.asarray(terminated) + 1
    return reward + gamma * not_terminal * next_value - value
'''),
    # -- n_step_returns ---------------------------------------------------------------------
    ("n_step_returns", "not resetting at episode ends (the sum runs into the next episode)",
     _nstep(stop="j == t + n - 1 or j == T - 1")),
    ("n_step_returns", "no bootstrap at a truncation (done used as terminated)",
     _nstep(mask="(1.0 - done[j])")),
    ("n_step_returns", "bootstraps through termination", _nstep(mask="1.0")),
    ("n_step_returns", "one step too many (n + 1 rewards)",
     _nstep(stop="done[j] or j == t + n or j == T - 1", horizon="min(t + n + 1, T)")),
    ("n_step_returns", "np.zeros_like(reward) for G: integer rewards truncated",
     _nstep().replace("reward, next_value = np.asarray(reward, dtype=float), np.asarray("
                      "next_value, dtype=float)", "reward, next_value = np.asarray(reward), "
                      "np.asarray(next_value, dtype=float)").replace("G = np.zeros(T)",
                                                                     "G = np.zeros_like(reward)")),
    ("n_step_returns", "zeroes terminal values in the caller's next_value (next_value *= ...)",
     _nstep(mask="1.0").replace("    T = len(reward)\n",
                                "    next_value *= 1.0 - terminated\n    T = len(reward)\n")),
    # -- gae --------------------------------------------------------------------------------
    ("gae", "not resetting at episode ends",
     _gae(step="delta[t] + gamma * lam * running")),
    ("gae", "bootstrapping through termination",
     _gae(delta="reward + gamma * next_value - value")),
    ("gae", "no bootstrap at a truncation in delta (done used as terminated)",
     _gae(delta="reward + gamma * (1.0 - done) * next_value - value")),
    ("gae", "decays by gamma alone (lambda ignored)",
     _gae(step="delta[t] + gamma * (1.0 - done[t]) * running")),
    ("gae", "accumulated forwards instead of backwards",
     _gae(order="range(len(delta))", step="delta[t] + gamma * lam * (1.0 - done[t]) * running")),
    ("gae", "np.zeros_like(reward) for A: integer rewards truncated",
     _gae().replace("A = np.zeros(len(delta))", "A = np.zeros_like(np.asarray(reward_in))")
     .replace("def gae(reward,", "def gae(reward_in,").replace(
         "(np.asarray(a, dtype=float) for a in (reward, value, next_value))",
         "(np.asarray(a, dtype=float) for a in (reward_in, value, next_value))")),
    # (the eighth gae entry keeps the eighth td_errors entry from costing gae its points: the
    # solution's gae calls the student's td_errors)
    ("gae", "the sum cut at terminations only (runs on through a truncation)",
     _gae(step="delta[t] + gamma * lam * (1.0 - terminated[t]) * running")),
    ("gae", "discounts the caller's next_value in place (next_value *= ...)",
     _gae(delta="reward + next_value - value").replace(
         "    delta = ", "    next_value *= gamma * (1.0 - terminated)\n    delta = ")),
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
    ("ppo_clip_loss", "the ratio as exp(log_prob) / exp(old_log_prob) (0 / 0 near -1000)",
     _ppo(ratio="torch.exp(log_prob) / torch.exp(old_log_prob)")),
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
    ("td_errors", "a loop over the steps, flags tested with `if`", '''def td_errors(reward, value, next_value, terminated, gamma):
    out = []
    for r, v, nv, d in zip(reward, value, next_value, terminated):
        bootstrap = 0.0 if d else gamma * float(nv)
        out.append(float(r) + bootstrap - float(v))
    return np.array(out)
'''),
    ("n_step_returns", "recursion: G(t, k) = r_t + gamma G(t + 1, k - 1)", '''def n_step_returns(reward, next_value, terminated, done, gamma, n):
    T = len(reward)

    def g(t, k):
        """the return from step t with k rewards left to sum"""
        r = float(reward[t])
        if done[t] or k == 1 or t == T - 1:
            return r + (0.0 if terminated[t] else gamma * float(next_value[t]))
        return r + gamma * g(t + 1, k - 1)

    return np.array([g(t, n) for t in range(T)])
'''),
    ("gae", "recursion: A(t) = delta(t) + gamma lam A(t + 1) inside the episode", '''def gae(reward, value, next_value, terminated, done, gamma, lam):
    T = len(reward)

    def delta(t):
        bootstrap = 0.0 if terminated[t] else gamma * float(next_value[t])
        return float(reward[t]) + bootstrap - float(value[t])

    def advantage(t):
        if t == T - 1 or done[t]:
            return delta(t)
        return delta(t) + gamma * lam * advantage(t + 1)

    return np.array([advantage(t) for t in range(T)])
'''),
]

#: a second round of correct alternatives (each submission carries one per exercise)
CORRECT += [
    ("ppo_clip_loss", "the clip in log space: exp(clamp(log ratio, log(1 - eps), log(1 + eps)))", '''import math
def ppo_clip_loss(log_prob, old_log_prob, advantage, clip):
    log_ratio = log_prob - old_log_prob
    clipped = torch.exp(torch.clamp(log_ratio, math.log(1.0 - clip), math.log(1.0 + clip)))
    return -torch.min(torch.exp(log_ratio) * advantage, clipped * advantage).mean()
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
    ("PPO off-policy because of its ratio", ["the clip switches the gradient off beyond it"],
     ["The right choice"]),
    ("off-policy means model-based", ["no model is learned"], ["The right choice"]),
    # every hint of the test cells, fed its mistake
    ("bootstraps through termination (no mask)", ["multiply gamma V(x') by (1 - terminated)"], []),
    ("no bootstrap at the rollout's last step (a cut taken for a termination)",
     ["a truncated step (done but not terminated) still bootstraps"], []),
    ("sign flipped (V minus target)", ["delta is the target minus V(x_t)"], []),
    ("gamma on the reward too", ["gamma multiplies V(x_{t+1}) only"], []),
    ("mask inverted", ["the mask is (1 - terminated), not terminated"], []),
    ("np.zeros_like(reward) for delta: integer rewards truncated",
     ["td_errors, integer rewards", "integer rewards: compute in floats"], []),
    ("np.zeros_like(reward) for G: integer rewards truncated",
     ["n_step_returns, integer rewards", "integer rewards: compute in floats"], []),
    ("np.zeros_like(reward) for A: integer rewards truncated",
     ["gae, integer rewards", "integer rewards: compute in floats"], []),
    ("no bootstrap at a truncation in delta (done used as terminated)",
     ["mask delta with terminated, not done"], []),
    ("adds into the caller's reward array in place (delta += ...)",
     ["the caller's reward after the call (float rewards and flags)", "leave the arguments"], []),
    ("`-terminated + 1` as the mask: numpy refuses - on booleans",
     ["np.bool_ flags (td_errors)", "convert them with np.asarray(x, dtype=float)"], []),
    ("not resetting at episode ends (the sum runs into the next episode)",
     ["the sum must stop where the episode ends (done)"], []),
    ("no bootstrap at a truncation (done used as terminated)",
     ["a truncated step bootstraps: drop V only where terminated"], []),
    ("bootstraps through termination", ["a terminated step must not bootstrap"], []),
    ("one step too many (n + 1 rewards)", ["this is n + 1 (off by one)"], []),
    ("zeroes terminal values in the caller's next_value (next_value *= ...)",
     ["the caller's next_value after the call", "leave the arguments"], []),
    ("bootstrapping through termination", ["a terminated step's TD error has no bootstrap"], []),
    ("decays by gamma alone (lambda ignored)", ["the decay per step is gamma * lam"], []),
    ("accumulated forwards instead of backwards", ["A_t is computed backwards"], []),
    ("discounts the caller's next_value in place (next_value *= ...)",
     ["the caller's next_value after the call", "leave the arguments"], []),
    ("the critic's value detached in its own loss (the critic never learns)",
     ["do not detach V there"], []),
    ("the actor's sign flipped (+A log pi)", ["the actor's loss is -A log pi"], []),
    ("sum instead of mean", ["the mean over the batch, not the sum"], []),
    ("the advantage clipped instead of the ratio", ["clip the ratio, not the advantage"], []),
    ("the ratio upside down (old / new)", ["not its inverse"], []),
    ("no clip at all (the unclipped surrogate)", ["no clip: this is the unclipped surrogate"], []),
    ("the objective, not the loss (no minus sign)", ["minus the objective"], []),
    ("the ratio as exp(log_prob) / exp(old_log_prob) (0 / 0 near -1000)",
     ["exp(log_prob) alone underflows"], []),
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
