r"""Schedules for the step size :math:`\alpha`, the exploration rate :math:`\epsilon` and the
softmax temperature :math:`\tau`: small callables of a counter.

**The protocol.** Every model-free learner of rl101 (:mod:`rl101.td`, :mod:`rl101.control`,
:mod:`rl101.traces`) takes ``alpha``, ``epsilon`` and ``temperature`` as either

* a number: the value, held fixed for the whole run; or
* a :class:`Schedule`: a callable ``schedule(t) -> float`` that also says, through its
  attribute ``per``, what the counter ``t`` counts:

  ========== ==================================================================================
  ``per``    ``t`` is
  ========== ==================================================================================
  "episode"  the episode index ``0, 1, ..., n_episodes - 1``; read once at the start of each
             episode (the default, and the only choice for a plain function)
  "step"     the number of steps taken since the start of the run, over all episodes; read at
             every step
  "visit"    a visit count: for ``alpha``, :math:`n(s, a)`, the number of earlier updates of the
             pair being updated (:math:`n(s)` for state values); for ``epsilon`` and
             ``temperature``, :math:`n(s)`, the number of earlier action choices in the state
  ========== ==================================================================================

* a plain function ``f(episode) -> float`` (it is wrapped as ``per="episode"``, and each value
  it returns is checked).

The decks' formulas are here as :func:`constant`, :func:`linear_decay`,
:func:`exponential_decay` (the Aguzzi deck, "Q-learning -- practical tips") and
:func:`inverse_count` (:math:`\alpha = 1 / (1 + n(s, a))`, the SCOOL deck, the topic notes).
A learner validates the whole range of a schedule before it starts (``alpha`` and ``epsilon`` in
:math:`[0, 1]`, ``temperature`` positive), so a bad schedule fails at once with a
``ValueError``, not after an hour of training.

Examples
--------
>>> eps = linear_decay(1.0, 0.05, 200)           # epsilon = max(0.05, 1 - t / 200)
>>> eps(0), eps(100), eps(500)
(1.0, 0.5, 0.05)
>>> alpha = inverse_count()                        # alpha = 1 / (1 + n(s, a))
>>> alpha(0), alpha(3)
(1.0, 0.25)
>>> decay = exponential_decay(1.0, 0.01, 0.001, per="step")

References: the Aguzzi deck (G. Aguzzi), "epsilon-decay" and learning-rate decay; the SCOOL deck
(P. Preux), :math:`\alpha(x, a) = 1 / (n(x, a) + 1)` and the Robbins-Monro conditions; Sutton &
Barto (2018), section 2.5 (equation 2.7) and section 6.4 (SARSA converges when the policy is
greedy in the limit with infinite exploration, GLIE); Robbins & Monro (1951); Singh, Jaakkola,
Littman & Szepesvari (2000).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rl101 import _checks as ck

__all__ = [
    "PER",
    "Constant",
    "ExponentialDecay",
    "FunctionSchedule",
    "InverseCount",
    "LinearDecay",
    "Schedule",
    "as_schedule",
    "constant",
    "exponential_decay",
    "inverse_count",
    "linear_decay",
]

#: What a schedule's counter may count.
PER = ("episode", "step", "visit")


def _number(value, name: str) -> float:
    """A real number, not NaN (infinite allowed: an upper bound may be ``inf``)."""
    return ck.check_number(value, name, finite=False)


def _check_per(per: str) -> str:
    return ck.check_kind(per, PER, "per")


class Schedule:
    """Base class: a value as a function of a counter ``t`` (see the module docstring).

    Subclasses define ``__call__(t) -> float``, the attribute ``per`` and :meth:`bounds`.
    """

    per: str = "episode"

    def __call__(self, t: int) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def bounds(self) -> tuple[float, float] | None:
        """``(lowest, highest)`` value over all ``t >= 0``, or ``None`` if unknown."""
        return None


@dataclass(frozen=True)
class Constant(Schedule):
    r"""The same value for every ``t``: :math:`v_t = v`."""

    value: float
    per: str = "episode"

    def __post_init__(self):
        object.__setattr__(self, "value", _number(self.value, "value"))
        _check_per(self.per)

    def __call__(self, t: int) -> float:
        return self.value

    def bounds(self) -> tuple[float, float]:
        return self.value, self.value


@dataclass(frozen=True)
class LinearDecay(Schedule):
    r"""The Aguzzi deck's linear decay, :math:`v_t = \max(v_{min}, v_{max} - t / d)`.

    ``start`` is :math:`v_{max}`, ``end`` is :math:`v_{min}`, ``decay`` is :math:`d` (the deck's
    :math:`\epsilon_{decay}`): the value drops by ``1 / decay`` per unit of ``t`` and reaches
    ``end`` at :math:`t = (v_{max} - v_{min})\, d`.
    """

    start: float
    end: float
    decay: float
    per: str = "episode"

    def __post_init__(self):
        for name in ("start", "end", "decay"):
            object.__setattr__(self, name, _number(getattr(self, name), name))
        if self.decay <= 0 or math.isinf(self.decay):
            raise ValueError(f"decay must be positive and finite; got {self.decay}")
        if self.end > self.start:
            raise ValueError(
                f"a linear decay goes down: end ({self.end}) must not exceed start ({self.start})"
            )
        _check_per(self.per)

    def __call__(self, t: int) -> float:
        return max(self.end, self.start - t / self.decay)

    def bounds(self) -> tuple[float, float]:
        return self.end, self.start


@dataclass(frozen=True)
class ExponentialDecay(Schedule):
    r"""The Aguzzi deck's exponential decay,
    :math:`v_t = v_{min} + (v_{max} - v_{min})\, e^{-\kappa t}`.

    ``start`` is :math:`v_{max}` (the value at ``t = 0``), ``end`` is :math:`v_{min}` (the
    limit), ``rate`` is :math:`\kappa \ge 0` (the deck writes :math:`\lambda`; the book keeps
    :math:`\lambda` for traces).
    """

    start: float
    end: float
    rate: float
    per: str = "episode"

    def __post_init__(self):
        for name in ("start", "end", "rate"):
            object.__setattr__(self, name, _number(getattr(self, name), name))
        if self.rate < 0 or math.isinf(self.rate):
            raise ValueError(f"rate must be non-negative and finite; got {self.rate}")
        _check_per(self.per)

    def __call__(self, t: int) -> float:
        return self.end + (self.start - self.end) * math.exp(-self.rate * t)

    def bounds(self) -> tuple[float, float]:
        return min(self.start, self.end), max(self.start, self.end)


@dataclass(frozen=True)
class InverseCount(Schedule):
    r"""A step size from a visit count: :math:`\alpha = 1 / (1 + n)^{p}`.

    With ``per="visit"`` (the default) ``n`` is :math:`n(s, a)`, the number of earlier updates
    of the pair (for ``alpha``), or :math:`n(s)` (for state values, and for ``epsilon``: a
    GLIE exploration rate). ``power = 1`` is the decks' :math:`\alpha(x, a) = 1/(n(x, a) + 1)`:
    the first update of a pair takes :math:`\alpha = 1` and the estimate is then the running
    mean of its targets. The Robbins-Monro conditions :math:`\sum_n \alpha_n = \infty`,
    :math:`\sum_n \alpha_n^2 < \infty` hold for :math:`1/2 < p \le 1`.
    """

    power: float = 1.0
    per: str = "visit"

    def __post_init__(self):
        object.__setattr__(self, "power", _number(self.power, "power"))
        if self.power <= 0 or math.isinf(self.power):
            raise ValueError(f"power must be positive and finite; got {self.power}")
        _check_per(self.per)

    def __call__(self, t: int) -> float:
        return (1.0 + t) ** -self.power

    def bounds(self) -> tuple[float, float]:
        return 0.0, 1.0


@dataclass(frozen=True)
class FunctionSchedule(Schedule):
    """A user function ``fn(t) -> float`` as a schedule; its values are checked as they come."""

    fn: Callable[[int], float]
    per: str = "episode"

    def __post_init__(self):
        ck.check_callable(self.fn, "fn", optional=False)
        _check_per(self.per)

    def __call__(self, t: int) -> float:
        return self.fn(t)


# -- the factories: the names the book and the exercises use -------------------------------
def constant(value: float, *, per: str = "episode") -> Constant:
    r"""A constant schedule, :math:`v_t = v` (the same as passing the number itself)."""
    return Constant(value, per)


def linear_decay(
    start: float, end: float, decay: float | None = None, *, n: int | None = None,
    per: str = "episode",
) -> LinearDecay:
    r"""Linear decay, exactly as the Aguzzi deck writes it:

    .. math:: \epsilon_t = \max\left(\epsilon_{min},\ \epsilon_{max} - \frac{t}{\epsilon_{decay}}
              \right)

    with ``start`` :math:`= \epsilon_{max}`, ``end`` :math:`= \epsilon_{min}`, ``decay``
    :math:`= \epsilon_{decay}` (the same formula for the learning rate,
    :math:`\alpha_t = \max(\alpha_{min}, \alpha_{max} - t / \alpha_{decay})`).

    Alternatively give ``n``, the value of ``t`` at which ``end`` is reached; then
    :math:`\epsilon_{decay} = n / (\epsilon_{max} - \epsilon_{min})`. Give exactly one of
    ``decay`` and ``n``.

    Reference: the Aguzzi deck, "Q-learning -- practical tips" (epsilon-decay, learning rate).
    """
    if (decay is None) == (n is None):
        raise ValueError("give exactly one of decay (the deck's epsilon_decay) and n")
    if n is not None:
        n = _number(n, "n")
        if n <= 0:
            raise ValueError(f"n must be positive; got {n}")
        start_f, end_f = _number(start, "start"), _number(end, "end")
        if start_f == end_f:
            return LinearDecay(start_f, end_f, 1.0, per)
        decay = n / (start_f - end_f) if start_f > end_f else -1.0  # -1: rejected below
        if decay < 0:
            raise ValueError(
                f"a linear decay goes down: end ({end_f}) must not exceed start ({start_f})"
            )
    return LinearDecay(start, end, decay, per)


def exponential_decay(start: float, end: float, rate: float, *, per: str = "episode"
                      ) -> ExponentialDecay:
    r"""Exponential decay, exactly as the Aguzzi deck writes it:

    .. math:: \epsilon_t = \epsilon_{min} + (\epsilon_{max} - \epsilon_{min})\, e^{-\kappa t}

    with ``start`` :math:`= \epsilon_{max}`, ``end`` :math:`= \epsilon_{min}`, ``rate``
    :math:`= \kappa` (the deck's :math:`\lambda`).

    Reference: the Aguzzi deck, "Q-learning -- practical tips" (epsilon-decay).
    """
    return ExponentialDecay(start, end, rate, per)


def inverse_count(power: float = 1.0, *, per: str = "visit") -> InverseCount:
    r"""The visit-count step size :math:`\alpha(s, a) = 1 / (1 + n(s, a))` (``power = 1``).

    ``n(s, a)`` counts the earlier updates of the pair, so the first update uses
    :math:`\alpha = 1`. The SCOOL deck: :math:`\alpha(x, a) \equiv 1/(n(x, a) + 1)`;
    the topic notes (worked example): :math:`\alpha = 1/(1 + \text{visits}(s, a))`.
    See :class:`InverseCount`.
    """
    return InverseCount(power, per)


def as_schedule(value, *, name: str, low: float, high: float, low_open: bool = False
                ) -> Schedule:
    """Turn a learner's ``alpha`` / ``epsilon`` / ``temperature`` argument into a schedule.

    A number becomes a :class:`Constant`, a plain callable a :class:`FunctionSchedule` of the
    episode index whose values are checked one by one; a :class:`Schedule` is kept. The range
    ``[low, high]`` (``(low, high]`` with ``low_open``) is checked on the number, or on the
    schedule's :meth:`~Schedule.bounds`.

    Raises
    ------
    TypeError
        Neither a number nor a schedule nor a callable.
    ValueError
        Outside the allowed range (the message names the argument and the range).
    """
    rng_txt = f"{'(' if low_open else '['}{low:g}, {high:g}]"

    def check(v: float, what: str) -> None:
        if math.isnan(v) or v > high or v < low or (low_open and v == low):
            raise ValueError(f"{name} must lie in {rng_txt}; got {what}")

    if isinstance(value, Schedule):
        b = value.bounds()
        if b is not None:
            lo, hi = b
            if lo == hi:
                check(lo, f"{lo:g}")
            else:
                check(hi, f"a schedule reaching {hi:g}")
                # the lowest value of a decay is its limit; an open bound may be approached
                if lo < low or (low_open and lo == low and not isinstance(value, InverseCount)):
                    check(lo, f"a schedule reaching {lo:g}")
        if isinstance(value, FunctionSchedule):
            return _checked(value, check)
        return value
    if callable(value):
        return _checked(FunctionSchedule(value, "episode"), check)
    try:
        v = _number(value, name)
    except TypeError:
        raise TypeError(
            f"{name} must be a number or a schedule (see rl101.schedules); got {value!r}"
        ) from None
    check(v, f"{v:g}")
    return Constant(v)


def _checked(schedule: FunctionSchedule, check) -> FunctionSchedule:
    fn = schedule.fn

    def checked(t):
        v = _number(fn(t), "a schedule value")
        check(v, f"{v:g} at t = {t}")
        return v

    return FunctionSchedule(checked, schedule.per)
