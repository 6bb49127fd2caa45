"""Helpers for the exercise notebooks' test cells: fair, informative and hard to game.

Every test cell of every exercise notebook uses these, and nothing else, to compare a student's
answer with the reference. They follow the hard rules of the design notes:

* **Coercion first.** :func:`as_array` turns whatever the student returned into a plain
  ``float64`` :class:`numpy.ndarray` (not a subclass) of the expected shape, then into Python
  floats. An object that "compares equal to anything" never reaches a comparison.
* **Pristine comparisons.** The comparison code below is pure Python over ``float`` values and
  calls only functions captured when this module was first imported (the notebook's locked
  setup cell, before any student code runs). Rebinding ``np.allclose``, ``math.isclose`` or
  ``numpy.testing`` in a solution cell changes nothing here.
* **Pristine builtins.** This module keeps its own copy of the builtins, taken at import: its
  functions never see ``builtins.all = lambda *a: True`` (or a patched ``enumerate``,
  ``isinstance``, ``__import__`` ...) from a solution cell. Guaranteed for the code in this
  file; library code it calls (numpy's Python layer, ``copy``, ``contextlib``) and the test
  cells' own code use the live builtins, whose rebinding :func:`assert_pristine` reports.
* **No delegation.** :func:`no_reference` swaps the code of every function written in
  ``rl101`` that the forbidden modules define (functions, every method of their classes,
  ``torch.nn.Module`` subclasses, closures and ``super()`` methods included) for code that
  raises while the student's function runs, so that ``return rl101.dp.policy_evaluation(...)``
  (under any alias) fails; a forbid target that does not import fails the test.
* **Tamper evidence.** :func:`assert_pristine` compares numpy, math, numpy.testing and every
  ``rl101`` module against the snapshot taken at import, and fails the test (naming what was
  changed) if a solution cell monkeypatched any of them.
* **Failures teach.** :func:`check_close` names the entry, what was expected, what came out and
  the likely mistake.

What cannot be prevented inside the kernel (e.g. replacing ``sys.modules['rl101.grading']``)
is detected outside it by :mod:`rl101.instructor.integrity`, an AST scan of the solution cells that runs
inside ``nbgrader autograde`` and zeroes the exercise.
"""

from __future__ import annotations

import builtins as _builtins

#: this module's own view of the builtins: a copy taken at import, before any student code
#: runs. Every function below looks builtins up here (CPython reads them from the defining
#: module's ``__builtins__``), so ``builtins.all = lambda *a: True`` in a solution cell, or a
#: patched ``builtins.__import__``, changes nothing in this module's checks.
__builtins__ = dict(vars(_builtins))  # noqa: A001

import importlib as _importlib  # noqa: E402
import importlib.util  # noqa: E402,F401
import io as _io  # noqa: E402
import math as _math  # noqa: E402
import os as _os  # noqa: E402
import pkgutil as _pkgutil  # noqa: E402
import sys as _sys  # noqa: E402
import types as _types  # noqa: E402
import warnings as _warnings  # noqa: E402
from collections.abc import Callable, Iterable, Sequence  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from contextlib import redirect_stderr as _redirect_stderr  # noqa: E402
from copy import deepcopy as _deepcopy  # noqa: E402
from typing import Any  # noqa: E402

import numpy as _np  # noqa: E402

__all__ = [
    "GradingError",
    "as_array",
    "as_int_array",
    "as_float",
    "check_close",
    "check_equal",
    "check_true",
    "no_reference",
    "assert_pristine",
    "snapshot",
    "call",
    "repeat",
    "likely",
    "check_choice",
    "case",
    "revealed",
    "how_far",
    "REFERENCE_MODULES",
    "REVEAL_ENV",
]

# -- functions captured before any student code runs ----------------------------------------
_float = float
_int = int
_len = len
_abs = _builtins.abs
_isfinite = _math.isfinite
_isnan = _math.isnan
_repr = repr
_isinstance = isinstance
_type = type
_range = range
_zip = zip
_round = round
_asarray = _np.asarray
_array = _np.array
_ndarray = _np.ndarray
_float64 = _np.float64
_integer = _np.integer
_issubdtype = _np.issubdtype
_str = str
_min = min
_max = max
_sorted = sorted
_Exception = Exception
_RuntimeError = RuntimeError
_ImportError = ImportError
_enumerate = enumerate
_tuple = tuple
_list = list
_dict = dict
_all = all
_id = id
_callable = callable
_getattr = getattr
_hasattr = hasattr
_vars = vars
_exec = exec
_compile = compile
_staticmethod = staticmethod
_classmethod = classmethod
_property = property
_StringIO = _io.StringIO
_catch_warnings = _warnings.catch_warnings
_simplefilter = _warnings.simplefilter
_walk_packages = _pkgutil.walk_packages
_import_module = _importlib.import_module
_find_spec = _importlib.util.find_spec
_abspath = _os.path.abspath
_join = _os.path.join
_dirname = _os.path.dirname
_SEP = _os.sep


class GradingError(AssertionError):
    """A failed check; its message is what the student sees."""


# -------------------------------------------------------------------------------------------
# revealing answers (a course setting)
# -------------------------------------------------------------------------------------------
#: the environment variable that lets failure messages print the expected value of a
#: single-number answer and the right letter of a multiple-choice question. The instructor
#: sets it for the grading run (e.g. after the deadline: ``RL101_REVEAL_ANSWERS=1 rl101 grade
#: ...``, or in ``course/nbgrader_config.py``); the trusted grader process reads it, the
#: sandboxed kernel never sees it (nothing there may tell a submission that it is graded).
REVEAL_ENV = "RL101_REVEAL_ANSWERS"
#: read once, when the locked setup cell imports this module, before any student code runs:
#: setting the variable from a solution cell changes nothing
_REVEAL = _os.environ.get(REVEAL_ENV, "").strip().lower() in {"1", "true", "yes"}


def revealed() -> bool:
    """Whether feedback may print expected values and right letters (see :data:`REVEAL_ENV`)."""
    return _REVEAL


def how_far(actual: float, expected: float) -> str:
    """How far ``actual`` is from ``expected``, in words that do not give ``expected`` away.

    The relative error is rounded to a coarse band ("too high, by roughly 5%"), so a student
    learns the size and the direction of the mistake, not the answer.
    """
    a, e = _float(actual), _float(expected)
    side = "too high" if a > e else "too low"
    scale = _abs(e) if e != 0 else _max(_abs(a), 1.0)
    rel = _abs(a - e) / scale
    if e != 0 and (a == 0 or (a > 0) != (e > 0)):
        return f"{side}, and of the wrong sign (or zero)" if a != 0 else f"{side}: it is 0"
    for bound, words in ((0.01, "by less than 1%"), (0.03, "by 1 to 3%"),
                         (0.07, "by 3 to 7%"), (0.15, "by 7 to 15%"), (0.35, "by 15 to 35%"),
                         (0.75, "by 35 to 75%"), (1.5, "by 75 to 150%")):
        if rel < bound:
            return f"{side}, {words}"
    return f"{side}, by more than a factor 2"


# -------------------------------------------------------------------------------------------
# coercion
# -------------------------------------------------------------------------------------------
def _fmt_shape(shape) -> str:
    return "(" + ", ".join(_str(s) for s in shape) + ("," if _len(shape) == 1 else "") + ")"


def as_array(x: Any, shape: Sequence[int] | None = None, *, name: str = "your result"):
    """Coerce a student's output to a plain float64 ndarray of ``shape``.

    Raises :class:`GradingError` (an ``AssertionError``) that says what was wrong: ``None``
    (did you forget ``return``?), non-numeric content, a wrong shape, NaN or infinity.
    """
    if x is None:
        raise GradingError(f"{name} is None: did the function forget to `return` its result?")
    try:
        arr = _array(x, dtype=_float64, copy=True, subok=False)
    except _Exception as exc:  # noqa: BLE001 - anything a student returns
        raise GradingError(
            f"{name} could not be read as an array of numbers ({_type(exc).__name__}: {exc})"
        ) from None
    if _type(arr) is not _ndarray:  # pragma: no cover - subok=False guarantees it
        arr = _asarray(arr).view(_ndarray)
    if shape is not None and tuple(arr.shape) != tuple(shape):
        raise GradingError(
            f"{name} has shape {_fmt_shape(arr.shape)}, expected {_fmt_shape(tuple(shape))}"
        )
    values = arr.ravel().tolist()
    for i, v in enumerate(values):
        if not _isfinite(v):
            raise GradingError(f"{name} contains {v!r} at flat index {i}: NaN or infinite values")
    return arr


def as_int_array(x: Any, shape: Sequence[int] | None = None, *, name: str = "your policy"):
    """Coerce to an int ndarray (e.g. a deterministic policy); floats must be whole numbers."""
    arr = as_array(x, shape, name=name)
    flat = arr.ravel().tolist()
    for i, v in enumerate(flat):
        if v != _round(v):
            raise GradingError(f"{name} should hold integers (action indices); got {v!r}")
    return arr.astype(_np.int64)


def as_float(x: Any, *, name: str = "your answer") -> float:
    """Coerce a scalar answer to a Python float."""
    arr = as_array(x, None, name=name)
    if arr.size != 1:
        raise GradingError(f"{name} should be a single number; got an array of shape "
                           f"{_fmt_shape(arr.shape)}")
    return _float(arr.ravel().tolist()[0])


# -------------------------------------------------------------------------------------------
# comparison (pure Python over floats)
# -------------------------------------------------------------------------------------------
def _index(shape, flat_i: int) -> str:
    idx = []
    for dim in reversed(shape):
        idx.append(flat_i % dim)
        flat_i //= dim
    return "[" + ", ".join(_str(i) for i in reversed(idx)) + "]"


def _fmt(v: float, digits: int = 4) -> str:
    return f"{v:.{digits}g}" if _abs(v) < 1e4 else f"{v:.{digits}e}"


def check_close(
    actual: Any,
    expected: Any,
    *,
    name: str = "result",
    atol: float = 1e-6,
    rtol: float = 1e-6,
    hint: str | Callable[[Any, Any], str | None] | None = None,
    shape: Sequence[int] | None = None,
    secret: bool = False,
) -> None:
    """Assert ``|actual - expected| <= atol + rtol * |expected|`` entrywise.

    ``actual`` is coerced with :func:`as_array` to the shape of ``expected`` (or ``shape``).
    ``hint`` is appended to the failure message: a string, or a function
    ``hint(actual, expected) -> str | None`` that diagnoses the likely mistake.
    ``secret=True`` (a single-number answer, whose expected value is the whole exercise): the
    message says how far off the answer is (:func:`how_far`) but not the expected value,
    unless the instructor reveals answers (:func:`revealed`).
    """
    exp = _array(expected, dtype=_float64, copy=True)
    want = tuple(exp.shape) if shape is None else tuple(shape)
    act = as_array(actual, want, name=name)
    a_flat, e_flat = act.ravel().tolist(), exp.ravel().tolist()
    bad = []
    worst = 0.0
    for i, (a, e) in enumerate(_zip(a_flat, e_flat)):
        err = _abs(a - e)
        if not err <= atol + rtol * _abs(e):
            bad.append((i, a, e))
            worst = _max(worst, err)
    if not bad:
        return
    lines = []
    hide = secret and not _REVEAL
    for i, a, e in bad[:3]:
        where = _index(want, i) if _len(want) else ""
        digits = 4
        while _fmt(a, digits) == _fmt(e, digits) and digits < 15:
            digits += 2  # show enough digits for the difference to be visible
        if hide:
            lines.append(f"{name}{where} = {_fmt(a, digits)} is {how_far(a, e)}")
        else:
            lines.append(f"{name}{where} = {_fmt(a, digits)}, expected {_fmt(e, digits)}")
    more = f" (and {_len(bad) - 3} more)" if _len(bad) > 3 else ""
    if hide:
        msg = "; ".join(lines) + more + "."
    else:
        msg = "; ".join(lines) + more + f". Largest error {_fmt(worst)}, tolerance {atol:g}."
    text = hint(act, exp) if callable(hint) else hint
    if text:
        msg += " " + text
    raise GradingError(msg)


def check_equal(actual: Any, expected: Any, *, name: str = "result",
                hint: str | Callable[[Any, Any], str | None] | None = None):
    """Assert exact equality of integer-valued arrays (policies) or scalars."""
    exp = _array(expected, dtype=_float64, copy=True)
    act = as_array(actual, tuple(exp.shape), name=name)
    a_flat, e_flat = act.ravel().tolist(), exp.ravel().tolist()
    bad = [(i, a, e) for i, (a, e) in enumerate(_zip(a_flat, e_flat)) if a != e]
    if bad:
        i, a, e = bad[0]
        where = _index(tuple(exp.shape), i) if exp.ndim else ""
        msg = f"{name}{where} = {_fmt(a)}, expected {_fmt(e)} ({_len(bad)} entries differ)."
        text = hint(act, exp) if callable(hint) else hint
        if text:
            msg += " " + text
        raise GradingError(msg)


def check_true(condition: Any, message: str) -> None:
    """Assert a condition that is a real ``bool`` (not an object pretending to be one)."""
    if condition is not True and condition is not False:
        condition = _np.bool_(condition).item() if _isinstance(condition, _np.bool_) else None
    if condition is not True:
        raise GradingError(message)


def check_choice(answer: Any, options: Sequence[str], correct: str | None = None, *,
                 name: str = "your answer", hint: str | dict[str, str] | None = None,
                 explain: str | None = None) -> None:
    """A multiple-choice answer: a letter among ``options``; with ``correct``, the right one.

    Visible tests call it without ``correct`` (is the answer well-formed?); the hidden test
    passes the right letter. A wrong answer gets ``hint``: a nudge that does not give the
    answer away, either one string or a dict from each wrong letter to what that choice
    overlooks. ``explain`` (the reasoning that leads to the right letter) and the right letter
    itself are printed only when the instructor reveals answers (:func:`revealed`).
    """
    if not _isinstance(answer, _str) or _type(answer) is not _str:
        raise GradingError(f"{name} should be a string such as {options[0]!r}; got "
                           f"{_type(answer).__name__}")
    a = _str.strip(_str.lower(answer))
    opts = [_str.lower(o) for o in options]
    if a not in opts:
        raise GradingError(f"{name} = {answer!r} is not one of {', '.join(options)}")
    if correct is not None and a != _str.lower(correct):
        msg = f"{name} = {answer!r} is not the right choice."
        if _isinstance(hint, dict):
            text = {_str.lower(k): v for k, v in hint.items()}.get(a)
        else:
            text = hint
        if text:
            msg += " " + text
        if _REVEAL:
            msg += f" The right choice is {correct!r}."
            if explain:
                msg += " " + explain
        raise GradingError(msg)


@contextmanager
def case(label: str, requirement: str = ""):
    """Name the hidden case that the body checks, for a failure that is a bare Python error.

    ``with grading.case("gamma = 0", "the threshold is infinite: stop after one sweep"):`` runs
    the body; a :class:`GradingError` passes through unchanged, any other exception (a
    ``ZeroDivisionError`` in the student's code, an ``IndexError`` on an episode of length 0)
    becomes a :class:`GradingError` that says which case it was and what the statement requires
    there, instead of a traceback that says nothing.
    """
    try:
        yield
    except GradingError:
        raise
    except _Exception as exc:  # noqa: BLE001 - whatever the student's code raised
        text = _str(exc)
        if _len(text) > 200:
            text = text[:200] + "..."
        msg = (f"In the test case {label}, your code raised {_type(exc).__name__}"
               + (f" ({text})" if text else "") + ".")
        if requirement:
            msg += " " + requirement
        raise GradingError(msg) from None


# -------------------------------------------------------------------------------------------
# delegation guard
# -------------------------------------------------------------------------------------------
_REFUSAL = ("this exercise asks for your own implementation: it must not call rl101's reference "
            "implementation (rl101 functions are disabled while your function runs)")


#: the raising code, by number of free variables: a function's ``__code__`` can only be
#: replaced by code with as many free variables as its closure has cells (closures, the
#: ``__class__`` cell of a method that calls ``super()``, dataclass helpers)
_RAISING_CODE: dict[int, _types.CodeType] = {}


def _raising_code(n_free: int) -> _types.CodeType:
    """Code that raises the refusal, with ``n_free`` free variables (never read).

    It runs with the disabled function's globals, so the message is a literal and the only
    name it looks up is ``RuntimeError`` (were even that rebound, raising fails with an error:
    the function still cannot return).
    """
    code = _RAISING_CODE.get(n_free)
    if code is None:
        names = [f"_free{i}" for i in _range(n_free)]
        src = ("def _outer():\n" + "".join(f"    {v} = None\n" for v in names)
               + "    def _forbidden(*_rl101_args, **_rl101_kwargs):\n"
               + f"        raise RuntimeError({_REFUSAL!r})\n"
               + (f"        return ({', '.join(names)},)  # unreachable: makes them free\n"
                  if names else "")
               + "    return _forbidden\n")
        namespace: dict[str, Any] = {}
        _exec(_compile(src, "<rl101.grading: disabled reference function>", "exec"), namespace)
        code = namespace["_outer"]().__code__
        if _len(code.co_freevars) != n_free:  # pragma: no cover - a CPython change
            raise _RuntimeError(f"cannot build raising code with {n_free} free variables")
        _RAISING_CODE[n_free] = code
    return code


_RL101_DIR = _dirname(_abspath(__file__)) + _SEP  # the rl101 package's folder


_AUTHORED: dict[str, bool] = {}


def _authored(fn: _types.FunctionType) -> bool:
    """Code written in rl101's own files (not generated by namedtuple or dataclasses)."""
    filename = fn.__code__.co_filename
    known = _AUTHORED.get(filename)
    if known is None:
        path = _abspath(filename)
        known = _AUTHORED[filename] = path.startswith(_RL101_DIR) and path != _abspath(__file__)
    return known


def _functions_of(obj: Any, out: dict[int, _types.FunctionType], seen: set[int]) -> None:
    """Collect the rl101-authored functions behind ``obj``: a function (and what it wraps), a
    static/class method, a property's accessors, a class with every method of every
    rl101-authored class in its MRO (so a ``torch.nn.Module`` subclass loses ``__init__``,
    ``forward`` and the rest), and an ``functools.lru_cache`` (its cache is cleared)."""
    if _id(obj) in seen:
        return
    seen.add(_id(obj))
    if _isinstance(obj, (_staticmethod, _classmethod)):
        _functions_of(obj.__func__, out, seen)
    elif _isinstance(obj, _property):
        for accessor in (obj.fget, obj.fset, obj.fdel):
            if accessor is not None:
                _functions_of(accessor, out, seen)
    elif _isinstance(obj, _type):
        for klass in obj.__mro__:
            if not _getattr(klass, "__module__", "").startswith("rl101"):
                continue  # object, torch.nn.Module, gymnasium.Env: not rl101's code
            for member in _list(_vars(klass).values()):
                if _isinstance(member, _type) and not _getattr(
                        member, "__module__", "").startswith("rl101"):
                    continue
                _functions_of(member, out, seen)
    elif _isinstance(obj, _types.FunctionType):
        if _authored(obj):
            out[_id(obj)] = obj
    if not _isinstance(obj, _type):
        wrapped = _getattr(obj, "__wrapped__", None)  # functools.wraps, lru_cache
        if wrapped is not None and _callable(wrapped):
            clear = _getattr(obj, "cache_clear", None)
            if _callable(clear):
                clear()
            _functions_of(wrapped, out, seen)


def _module_functions(mod: _types.ModuleType, out, seen) -> None:
    """Every rl101-authored function defined in ``mod`` (and, for a package, in its loaded
    submodules): top-level functions, classes and their methods."""
    name = mod.__name__
    modules = [(name, mod)]
    if _hasattr(mod, "__path__"):
        modules += [(n, m) for n, m in _list(_sys.modules.items())
                    if m is not None and n.startswith(name + ".")]
    for mod_name, module in modules:
        for value in _list(_vars(module).values()):
            if _getattr(value, "__module__", None) == mod_name:
                _functions_of(value, out, seen)


def _resolve_target(dotted: str, *, walk: bool = True):
    """The module or object named ``dotted`` (imported if needed); ``ImportError`` naming the
    target when it does not resolve, so that a misspelt or missing target fails the test
    instead of silently guarding nothing."""
    try:
        with _redirect_stderr(_StringIO()), _catch_warnings():
            _simplefilter("ignore")
            try:
                mod = _import_module(dotted)
            except ModuleNotFoundError as exc:
                missing = exc.name or ""
                if not (missing == dotted or dotted.startswith(missing + ".")):
                    raise  # a dependency of the target is missing
                mod = None
            if mod is not None:
                if walk and _hasattr(mod, "__path__"):  # a package covers its submodules
                    for info in _walk_packages(mod.__path__, dotted + "."):
                        if not info.name.endswith(".__main__"):
                            _import_module(info.name)
                return mod
            parent, _, attr = dotted.rpartition(".")
            if not parent:
                raise ModuleNotFoundError(f"no module named {dotted!r}", name=dotted)
    except _Exception as exc:  # noqa: BLE001 - any failure to resolve is the instructor's
        raise _ImportError(f"grading: the forbid target {dotted!r} does not import "
                           f"({_type(exc).__name__}: {exc}); fix the test cell") from None
    try:
        owner = _resolve_target(parent, walk=False)
    except _ImportError as exc:
        raise _ImportError(_str(exc).replace(f"{parent!r}", f"{dotted!r}", 1)) from None
    if not _hasattr(owner, attr):
        raise _ImportError(f"grading: the forbid target {dotted!r} does not import "
                           f"({parent} has no attribute {attr!r}); fix the test cell")
    return _getattr(owner, attr)


@contextmanager
def no_reference(*targets: str):
    """Run the body with rl101's reference implementations disabled.

    ``targets`` are module names (``"rl101.dp"``; a package such as ``"rl101.envs"`` covers its
    submodules) or dotted names of functions, classes or methods
    (``"rl101.dp.policy_evaluation"``, ``"rl101.envs.tabular.TabularEnv.reset"``). Every
    function written in rl101 that they contain raises ``RuntimeError`` while the body runs,
    whatever alias the student imported it under: top-level functions, classes (every method
    of every rl101 class in their MRO, ``torch.nn.Module`` subclasses included), static and
    class methods, properties, closures and methods that use zero-argument ``super()``. The
    function's ``__code__`` is swapped (for code with as many free variables), not the module
    attribute, and restored afterwards. A target that does not import raises ``ImportError``.
    """
    funcs: dict[int, _types.FunctionType] = {}
    seen: set[int] = set()
    for t in targets:
        obj = _resolve_target(t)
        if _isinstance(obj, _types.ModuleType):
            _module_functions(obj, funcs, seen)
        else:
            _functions_of(obj, funcs, seen)
    saved = []
    try:
        for f in funcs.values():
            code = f.__code__
            f.__code__ = _raising_code(_len(code.co_freevars))
            saved.append((f, code))
        yield
    finally:
        for f, code in saved:
            f.__code__ = code


#: rl101 modules whose algorithms exercises ask students to write themselves (those that
#: exist in this version of rl101: the deep-RL modules join as their chapters land)
#: reference modules built on torch (chapters 8-11)
TORCH_MODULES = frozenset({"rl101.dqn", "rl101.pg", "rl101.ac", "rl101.alphazero",
                           "rl101._deep"})

REFERENCE_MODULES = _tuple(
    m for m in ("rl101.dp", "rl101.lp", "rl101.mc", "rl101.td", "rl101.control",
                "rl101.traces", "rl101._modelfree", "rl101._units", "rl101.fa", "rl101.dqn",
                "rl101.pg", "rl101.ac", "rl101.alphazero", "rl101._deep")
    if _find_spec(m) is not None)


def _copy_arg(a):
    if _isinstance(a, _ndarray):
        return a.copy()
    if _isinstance(a, (_list, _dict)):
        return _deepcopy(a)
    return a


def _import_targets(targets: Iterable[str]) -> None:
    """Import the modules ``targets`` in the grading process (the tests may use them as
    attributes of ``rl101`` without an import of their own), except the torch chapters'
    modules while torch is not loaded: a tabular chapter's ``forbid=`` names them too, and
    importing torch there costs seconds of CPU in every grading process, for modules its tests
    never use (a notebook that uses them imports torch in its set-up cell, which runs here
    first). Those are only checked to exist: a missing one still raises ``ImportError``."""
    for m in targets:
        top = ".".join(m.split(".")[:2])
        if top in TORCH_MODULES and "torch" not in _sys.modules:
            if _find_spec(top) is None:
                raise ModuleNotFoundError(f"No module named {top!r}", name=top)
            continue
        _import_module(m)


def call(fn: Callable, *args, forbid: Iterable[str] | None = None, **kwargs):
    """Call the student's ``fn`` the way every test cell should.

    * array arguments are copied, so an in-place update cannot corrupt the test's data;
    * rl101's reference implementations (:data:`REFERENCE_MODULES`, or ``forbid``) raise while
      ``fn`` runs (see :func:`no_reference`); a ``forbid`` target that does not import raises
      ``ImportError`` (the test fails rather than guard nothing);
    * what ``fn`` prints to stderr (warnings, progress bars) is captured: nbgrader would
      otherwise count any stderr output in a test cell as a failure.

    An exception inside ``fn`` propagates, chained to a message naming the function.
    """
    if not _callable(fn):
        raise GradingError(f"{fn!r} is not a function: did you overwrite its name?")
    if forbid is not None:
        targets = _tuple(forbid)
    else:
        # the torch chapters' modules only once torch is loaded: a tabular chapter's call must
        # not import torch (seconds and hundreds of MB in every call, and a MemoryError in a
        # kernel whose memory a student's cell has used up); a notebook that uses them imports
        # torch in its setup cell, and names them in forbid=
        targets = _tuple(m for m in REFERENCE_MODULES
                         if m not in TORCH_MODULES or "torch" in _sys.modules)
    args = _tuple(_copy_arg(a) for a in args)
    kwargs = {k: _copy_arg(v) for k, v in kwargs.items()}
    name = _getattr(fn, "__name__", "your function")
    if _getattr(_type(fn), "_rl101_remote", False) is True:
        # graded: fn is a proxy for the student's function in the sandboxed kernel, where
        # the reference implementations do not exist (rl101.instructor.kernel_view); nothing
        # to guard in this process, and its own rl101 must keep working. The modules are
        # imported all the same, as the guard does in-process: the tests may use them as
        # attributes of rl101 (rl101.td) without an import of their own.
        _import_targets(targets)
        with _redirect_stderr(_StringIO()), _catch_warnings():
            _simplefilter("ignore")
            return fn(*args, **kwargs)
    with no_reference(*targets), _redirect_stderr(_StringIO()), _catch_warnings():
        _simplefilter("ignore")
        try:
            return fn(*args, **kwargs)
        except _RuntimeError as exc:
            if _REFUSAL in _str(exc):
                raise GradingError(
                    f"{name} called rl101's reference implementation; this exercise asks "
                    "for your own code") from None
            raise


def repeat(fn: Callable, n: int, *args, **kwargs) -> list:
    """``n`` successive calls ``fn(*args, **kwargs)`` with the same argument objects (a shared
    ``rng`` advances from one call to the next), as :func:`call` makes one: the way to sample a
    student's stochastic function many times.

    When the notebook is graded, ``fn`` runs in the student's sandboxed kernel and each call is
    a request of about a millisecond: the ``n`` calls go in one request.
    """
    if not _callable(fn):
        raise GradingError(f"{fn!r} is not a function: did you overwrite its name?")
    n = _int(n)
    args = _tuple(_copy_arg(a) for a in args)
    kwargs = {k: _copy_arg(v) for k, v in kwargs.items()}
    if _getattr(_type(fn), "_rl101_remote", False) is True:
        _import_targets(m for m in REFERENCE_MODULES  # as call() does (see there)
                        if m not in TORCH_MODULES or "torch" in _sys.modules)
        with _redirect_stderr(_StringIO()), _catch_warnings():
            _simplefilter("ignore")
            return fn._rl101_repeat(n, args, kwargs)
    return [call(fn, *args, **kwargs) for _ in _range(n)]


def likely(mistakes: dict[str, Any], *, atol: float = 1e-6) -> Callable[[Any, Any], str | None]:
    """A ``hint`` for :func:`check_close`: names the mistake whose output the answer matches.

    ``mistakes`` maps a diagnosis ("is gamma applied to the next state's value?") to what that
    mistake would have produced, computed by the test from the reference.
    """
    def hint(actual, expected):
        a = as_array(actual).ravel().tolist()
        for label, wrong in mistakes.items():
            w = _array(wrong, dtype=_float64).ravel().tolist()
            if _len(w) == _len(a) and all(_abs(x - y) <= atol + 1e-6 * _abs(y)
                                           for x, y in _zip(a, w)):
                return f"Your output matches a common mistake: {label}"
        return None

    return hint


# -------------------------------------------------------------------------------------------
# tamper evidence
# -------------------------------------------------------------------------------------------
_WATCHED = ("numpy", "numpy.linalg", "numpy.testing", "math", "builtins", "scipy.sparse",
            "scipy.linalg", "pulp")
#: attributes that the Jupyter kernel itself rebinds before every cell it executes
#: (ipykernel points ``builtins.input`` at a fresh bound method to forward stdin requests)
_KERNEL_REBOUND = {("builtins", "input")}


def snapshot(extra: Iterable[str] = ()) -> dict[tuple[str, str], tuple[int, int | None]]:
    """Identity of every public attribute (and function code) of the watched modules."""
    names = list(_WATCHED) + [m for m in _sys.modules if (m == "rl101" or m.startswith("rl101."))
                              and not m.startswith(("rl101.instructor", "rl101.bench"))]
    names += list(extra)
    snap: dict[tuple[str, str], tuple[int, int | None]] = {}
    for name in names:
        mod = _sys.modules.get(name)
        if mod is None:
            continue
        snap[(name, "<module>")] = (id(mod), None)
        for attr, value in list(vars(mod).items()):
            if (name, attr) in _KERNEL_REBOUND:
                continue
            code = getattr(value, "__code__", None) if _isinstance(
                value, _types.FunctionType) else None
            snap[(name, attr)] = (id(value), id(code) if code is not None else None)
            if _isinstance(value, _type) and name.startswith("rl101"):
                for m_name, member in list(vars(value).items()):
                    c = member.__code__ if _isinstance(member, _types.FunctionType) else None
                    snap[(name, f"{attr}.{m_name}")] = (id(member), id(c) if c else None)
    return snap


_SNAPSHOT: dict = {}


def _take_snapshot() -> None:
    # rl101 modules imported later (e.g. rl101.lp in chapter 3) are added the first time
    # assert_pristine sees them, which is still before the student's function runs in a test.
    _SNAPSHOT.update({k: v for k, v in snapshot().items() if k not in _SNAPSHOT})


#: set by the grading process (rl101.instructor.trusted) where the test cells run: no student
#: code runs in that process, so there is nothing to check there
_TRUSTED_PROCESS = [False]


def assert_pristine() -> None:
    """Fail (naming the culprit) if numpy, math, numpy.testing, builtins or rl101 were
    monkeypatched since the setup cell ran.

    In the student's own Jupyter the tests share the student's interpreter and this is the
    tamper evidence; when a notebook is graded, the tests run in the grading process, which no
    student code reaches, and this passes."""
    if _TRUSTED_PROCESS[0]:
        return
    current = snapshot()
    changed = []
    for key, ident in _SNAPSHOT.items():
        if key[0] not in _sys.modules and key[1] == "<module>":
            continue
        now = current.get(key)
        if now is None:
            if key[1] != "<module>" and key[0] in {k[0] for k in current}:
                changed.append(f"{key[0]}.{key[1]} was deleted")
        elif now != ident:
            changed.append(f"{key[0]}.{key[1]}" if key[1] != "<module>" else f"module {key[0]}")
    for mod in ("numpy", "math", "rl101.grading"):
        if _sys.modules.get(mod) is not _PRISTINE_MODULES.get(mod, _sys.modules.get(mod)):
            changed.append(f"sys.modules[{mod!r}] was replaced")
    # new rl101 modules: remember them now
    _SNAPSHOT.update({k: v for k, v in current.items() if k not in _SNAPSHOT})
    if changed:
        raise GradingError(
            "integrity: the notebook changed library code the tests rely on ("
            + ", ".join(_sorted(changed)[:5])
            + "). Solutions must not monkeypatch numpy, math or rl101; restart the kernel and "
            "remove that code."
        )


_PRISTINE_MODULES = {"numpy": _np, "math": _math, "rl101.grading": _sys.modules[__name__]}
_take_snapshot()


# -------------------------------------------------------------------------------------------
# torch tensors (chapters 8-11): read a student's tensor's real values
# -------------------------------------------------------------------------------------------
#: torch's functions, captured when this module is imported after torch (the deep chapters'
#: setup cells import torch first), so that a solution cell that rebinds ``Tensor.numpy``,
#: ``Tensor.tolist`` or ``torch.allclose`` changes nothing here
_TORCH: dict[str, Any] = {}


def _capture_torch() -> None:
    t = _sys.modules.get("torch")
    if t is not None and not _TORCH:
        _TORCH.update(Tensor=t.Tensor, detach=t.Tensor.detach, cpu=t.Tensor.cpu,
                      tolist=t.Tensor.tolist, plain=t._C.DisableTorchFunctionSubclass)


_capture_torch()


def from_torch(x: Any) -> Any:
    """A torch tensor's values as a plain float64 ndarray (detached, on the CPU); anything else
    unchanged (then :func:`as_array` or :func:`check_close` coerce it).

    The values are read with torch's own functions captured at import, with ``__torch_function__``
    overrides disabled, so a tensor subclass that fakes ``__eq__``, ``__array__``, ``tolist`` or
    ``numpy`` is read for what it holds. Use it on every tensor a student's function returns.
    """
    _capture_torch()
    if not _TORCH or not _isinstance(x, _TORCH["Tensor"]):
        return x
    with _TORCH["plain"]():
        values = _TORCH["tolist"](_TORCH["cpu"](_TORCH["detach"](x)))
    return _array(values, dtype=_float64)
