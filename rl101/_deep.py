r"""The units shared by the deep learners' training loops (:mod:`rl101.pg`, :mod:`rl101.ac`).

One definition of each piece of arithmetic that more than one loop needs, so that the tests
of the unit cover every loop that uses it:

* :func:`value_loss` -- the critic's (or the learned baseline's) regression loss, one scale
  for every module;
* :func:`sample_categorical` -- one action per row of logits, drawn with ``rng``.

Private to the reference learners: the grading kernel withholds it with them
(:data:`rl101.instructor.kernel_view.WITHHELD_MODULES`). The public names are re-exported by
the chapter modules (``pg.value_loss`` and ``ac.value_loss`` are this function).
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["sample_categorical", "value_loss"]


def _as(x, like: torch.Tensor) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(like.dtype)
    return torch.as_tensor(np.asarray(x), dtype=like.dtype)


def value_loss(value: torch.Tensor, target, old_value=None, *,
               clip: float | None = None) -> torch.Tensor:
    r"""The critic's loss, the mean squared error :math:`\frac1B\sum_j (G_j - V_w(x_j))^2`,
    or with **value clipping** (PPO's implementation detail; Huang et al., 2022, detail 9):

    .. math:: \frac1B\sum_j \max\bigl((G_j - V_j)^2,\ (G_j - V^\text{old}_j -
              \mathrm{clip}(V_j - V^\text{old}_j, -\epsilon, \epsilon))^2\bigr)

    The target :math:`G_j` (a return, an n-step or :math:`\lambda`-return) is a constant: no
    gradient flows into it. ``clip=None``: no clipping (``old_value`` unused). No factor 1/2:
    a loop that wants one sets its value coefficient (A2C's and PPO's ``value_coef = 0.5``).
    Shapes: (B,) each -> scalar.
    """
    target = _as(target, value).detach()
    if target.shape != value.shape:
        raise ValueError(f"target {tuple(target.shape)} must have the shape of value "
                         f"{tuple(value.shape)}")
    err = (target - value).pow(2)
    if clip is None:
        return err.mean()
    old = _as(old_value, value).detach()
    v_clipped = old + torch.clamp(value - old, -float(clip), float(clip))
    return torch.max(err, (target - v_clipped).pow(2)).mean()


def sample_categorical(logits: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
    r"""One action per row of ``logits`` (N, A) -> (N,) ints, :math:`a \sim
    \mathrm{softmax}(h)`, by inverting the CDF with one uniform draw of ``rng`` per row:
    :math:`a = \#\{k : F_k < u\}`, :math:`F_k = \sum_{b \le k} \pi(b)` (capped at A - 1
    against rounding)."""
    p = torch.softmax(logits.detach(), dim=-1).double().numpy()
    u = rng.random(p.shape[0])[:, None]
    return np.minimum((np.cumsum(p, axis=1) < u).sum(axis=1), p.shape[1] - 1)
