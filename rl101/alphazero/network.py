r"""AlphaZero's policy-value network and its loss (Silver et al., 2017); part of
:mod:`rl101.alphazero`.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rl101._deep import init_linear_


# -- the network and its loss -----------------------------------------------------------------
class PolicyValueNet(nn.Module):
    r"""The policy-value network :math:`(p, v) = f_\theta(s)`: an MLP trunk (two hidden layers,
    ReLU) and two heads, the move logits ``(B, A)`` (:math:`p` = their softmax) and the value
    :math:`v \in [-1, 1]` ``(B,)`` (tanh), for the player to move.

    Input: ``game.encode_batch(states)``, ``(B, 2 * rows * cols)``. Weights drawn from
    ``generator`` (a ``torch.Generator``), uniformly in :math:`\pm 1/\sqrt{\text{fan-in}}`.
    """

    def __init__(self, n_inputs: int, n_actions: int, hidden: int = 128, *,
                 generator: torch.Generator):
        super().__init__()
        with torch.random.fork_rng(devices=[]):
            self.trunk = nn.Sequential(nn.Linear(n_inputs, hidden), nn.ReLU(),
                                       nn.Linear(hidden, hidden), nn.ReLU())
            self.policy_head = nn.Linear(hidden, n_actions)
            self.value_head = nn.Linear(hidden, 1)
        init_linear_(self, generator)  # uniform in +-1/sqrt(fan-in), from `generator`

    def forward(self, x):
        h = self.trunk(x)
        return self.policy_head(h), torch.tanh(self.value_head(h)).squeeze(-1)


def loss_terms(logits, value, pi, z, *, params=(), c: float = 1e-4, legal=None) -> dict:
    """The three terms of :func:`alphazero_loss` (``value``, ``policy``, ``l2``) and their sum
    (``loss``), as torch scalars."""
    logits = torch.as_tensor(logits)
    value = torch.as_tensor(value)
    pi = torch.as_tensor(pi, dtype=logits.dtype)
    z = torch.as_tensor(z, dtype=value.dtype)
    if legal is not None:
        legal = torch.as_tensor(legal, dtype=torch.bool)
        log_p = torch.log_softmax(logits.masked_fill(~legal, -math.inf), dim=-1)
        log_p = log_p.masked_fill(~legal, 0.0)  # pi is 0 there; 0 * -inf would be nan
    else:
        log_p = torch.log_softmax(logits, dim=-1)
    value_loss = ((z - value) ** 2).mean()
    policy_loss = -(pi * log_p).sum(dim=-1).mean()
    l2 = sum((p ** 2).sum() for p in params) if params else torch.zeros((), dtype=value.dtype)
    return {"loss": value_loss + policy_loss + c * l2, "value": value_loss,
            "policy": policy_loss, "l2": l2}


def alphazero_loss(logits, value, pi, z, *, params=(), c: float = 1e-4, legal=None):
    r"""The AlphaZero loss as the Lecture 13 deck writes it (Silver et al., 2017, eq. 1):

    .. math:: l = (z - v)^2 - \pi^\top \log p + c \lVert \theta \rVert^2,

    averaged over the batch: ``logits`` ``(B, A)`` (``p = softmax(logits)``, restricted to the
    ``legal`` moves if given), ``value`` :math:`v` ``(B,)``, the search's visit distribution
    ``pi`` ``(B, A)`` (the target: the cross-entropy is :math:`-\sum_a \pi(a) \log p(a)`, not
    the other way round), the outcome ``z`` ``(B,)`` from the mover's point of view, and the
    network's parameters ``params`` for the L2 term (weight ``c``; AlphaZero: :math:`10^{-4}`).
    """
    return loss_terms(logits, value, pi, z, params=params, c=c, legal=legal)["loss"]


def _check_count(n, name: str, *, zero: bool = False) -> int:
    """An integer (TypeError) at least 1, or at least 0 when ``zero`` (ValueError)."""
    from rl101 import _checks

    if not _checks.is_int(n):
        raise TypeError(f"{name} must be an integer; got {n!r}")
    if n < (0 if zero else 1):
        raise ValueError(f"{name} must be {'>= 0' if zero else 'a positive integer'}; got {n!r}")
    return int(n)
