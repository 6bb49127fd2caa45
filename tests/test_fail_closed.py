"""Grading fails closed (issue 7, item 3): no student value is read as a score, the delegation
guard disables every rl101 callable (closures and zero-argument ``super()`` included) and puts
it back, a forbid target that does not import fails the test, and patched builtins do not reach
``rl101.grading``'s checks.

The same properties are proven through the real ``nbgrader autograde`` on every chapter by
``tests/test_exercises.py`` (the ``fake-score`` submission and the ``cheats-*`` one that
rebinds ``grading``); these are the fast unit checks.
"""

from __future__ import annotations

import builtins
import dataclasses
import importlib
import inspect
import pkgutil
import sys
import types

import numpy as np
import pytest
from nbformat.v4 import new_code_cell, new_notebook, new_output

import rl101
from rl101 import grading

# -------------------------------------------------------------------------------------------
# scores: what nbgrader's determine_grade reads
# -------------------------------------------------------------------------------------------


def _test_cell(outputs, points=2):
    cell = new_code_cell("grading.assert_pristine()", metadata={"nbgrader": {
        "grade": True, "solution": False, "locked": True, "grade_id": "test_x",
        "points": points, "schema_version": 3}})
    cell.outputs = outputs
    return cell


def _result(text):
    return new_output("execute_result", data={"text/plain": text}, execution_count=1)


def _error():
    return new_output("error", ename="GradingError", evalue="wrong", traceback=["wrong"])


def _score(cell):
    from nbgrader.utils import determine_grade

    return determine_grade(cell)[0]


@pytest.mark.parametrize("outputs, before, after", [
    # a result first, then the failure: nbgrader reads the result (the found bug)
    ([_result("0.5"), _error()], 0.5, 0),
    ([_result("'True'"), _error()], 2, 0),
    ([_result("True"), _error()], 2, 0),
    ([new_output("display_data", data={"text/plain": "1"}), _result("1.5")], 1.5, 2),
    # a number alone was partial credit; without it the cell ran cleanly: full marks
    ([_result("0.5")], 0.5, 2),
    ([new_output("stream", name="stdout", text="ok\n")], 2, 2),
    ([new_output("stream", name="stderr", text="warning\n")], 0, 0),
    ([], 2, 2),
])
def test_results_in_test_cells_are_never_scores(outputs, before, after):
    from rl101.instructor.nbgrader_ext import FailClosedScores

    nb = new_notebook(cells=[_test_cell(outputs)])
    assert _score(nb.cells[0]) == before  # what nbgrader alone gives
    nb, _ = FailClosedScores().preprocess(nb, {})
    assert _score(nb.cells[0]) == after
    assert {o.output_type for o in nb.cells[0].outputs} <= {"stream", "error"}


def test_a_result_larger_than_the_points_no_longer_crashes_saving():
    from rl101.instructor.nbgrader_ext import FailClosedScores

    nb = new_notebook(cells=[_test_cell([_result("1000000000.0"), _error()])])
    with pytest.raises(ValueError, match="partial credit cannot be greater"):
        _score(nb.cells[0])
    nb, _ = FailClosedScores().preprocess(nb, {})
    assert _score(nb.cells[0]) == 0
    assert nb.metadata["rl101"]["dropped_results"] == {"test_x": 1}


def test_integrity_flag_is_the_first_output():
    from rl101.instructor.nbgrader_ext import IntegrityScan

    solution = new_code_cell("grading = 0\ndef f():\n    return 1", metadata={"nbgrader": {
        "grade": False, "solution": True, "locked": False, "grade_id": "x",
        "schema_version": 3}})
    setup = new_code_cell("from rl101 import grading", metadata={"nbgrader": {
        "grade": False, "solution": False, "locked": True, "grade_id": "setup",
        "schema_version": 3}})
    later = _test_cell([])
    later.metadata.nbgrader.grade_id = "test_y"
    before = _test_cell([])
    before.metadata.nbgrader.grade_id = "test_w"
    nb = new_notebook(cells=[setup, before, solution, _test_cell([_result("2")]), later])
    nb, _ = IntegrityScan().preprocess(nb, {})
    outputs = nb.cells[3].outputs
    assert outputs[0].output_type == "error" and outputs[0].ename == "IntegrityFlag"
    assert _score(nb.cells[3]) == 0
    # a rebound `grading` would make every later check pass: later tests are zeroed too
    assert _score(nb.cells[4]) == 0 and "'x' above" in nb.cells[4].outputs[0].evalue
    assert _score(nb.cells[1]) == 2


def test_the_integrity_message_says_what_was_zeroed_and_why():
    """A flag that is not local zeroes its exercise and every test cell below it: the flagged
    exercise's message says so (cell, line, construct), and a later exercise's message says
    that its own answer was not flagged and which cell above zeroed it; a local flag
    (``os._exit``) says that only its own exercise lost its points."""
    from rl101.instructor.nbgrader_ext import IntegrityScan

    def solution(gid, src):
        return new_code_cell(src, metadata={"nbgrader": {
            "grade": False, "solution": True, "locked": False, "grade_id": gid,
            "schema_version": 3}})

    def test(gid):
        cell = _test_cell([])
        cell.metadata.nbgrader.grade_id = gid
        return cell

    setup = new_code_cell("from rl101 import grading", metadata={"nbgrader": {
        "grade": False, "solution": False, "locked": True, "grade_id": "setup",
        "schema_version": 3}})
    nb = new_notebook(cells=[
        setup, solution("w", "def w():\n    return 0"), test("test_w"),
        solution("x", "def f():\n    return 1\ngrading = 0"), test("test_x"),
        solution("y", "def y():\n    return 2"), test("test_y_a"), test("test_y_b"),
        solution("z", "import os\ndef z():\n    os._exit(1)"), test("test_z")])
    nb, _ = IntegrityScan().preprocess(nb, {})
    msg = {c.metadata.nbgrader.grade_id: c.outputs[0].evalue for c in nb.cells
           if c.metadata.nbgrader.get("grade") and c.outputs}
    assert set(msg) == {"test_x", "test_y_a", "test_y_b", "test_z"}, msg
    assert _score(nb.cells[2]) == 2
    own = msg["test_x"]
    assert "zero points for this exercise and for every test cell below the solution cell 'x'" \
        in own, own
    assert "'x' was flagged (line 3: `grading = 0`" in own, own
    assert "can change what later tests rely on" in own, own
    for gid in ("test_y_a", "test_y_b"):
        later = msg[gid]
        assert "zero points for this test cell, although its own exercise was not flagged" \
            in later, later
        assert "The solution cell 'x' above it was flagged (line 3: `grading = 0`" in later
        assert "every test cell below 'x' is zeroed" in later, later
    # the kernel-killing flag is local: its own exercise only, and it says so; the earlier
    # rebinding still zeroes this cell, and the message names both
    last = msg["test_z"]
    assert "zero points for this exercise only" in last, last
    assert "'z' was flagged (line 3: `os._exit(1)`" in last, last
    assert "later exercises keep their points" in last, last
    assert "'x' above it was flagged" in last, last
    assert "zero points for this exercise:" not in " ".join(msg.values())


def test_the_config_drops_results_right_before_saving_grades():
    """course/nbgrader_config.py runs FailClosedScores after the scan, just before saving."""
    import ast
    from pathlib import Path

    config = Path(__file__).resolve().parent.parent / "course" / "nbgrader_config.py"
    for node in ast.walk(ast.parse(config.read_text())):
        if isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == (
                "c.Autograde.autograde_preprocessors"):
            chain = [ast.unparse(e) for e in node.value.elts]
            break
    else:
        raise AssertionError("no c.Autograde.autograde_preprocessors in the config")
    i = chain.index("FailClosedScores")
    assert chain.index("IntegrityScan") < i and chain[i + 1] == "SaveAutoGrades", chain


# -------------------------------------------------------------------------------------------
# the delegation guard over every rl101 callable
# -------------------------------------------------------------------------------------------
#: not library code: instructor tooling, benchmarks, the grading/test helpers, figures
NOT_LIBRARY = ("rl101.instructor", "rl101.bench", "rl101.grading", "rl101.testing",
               "rl101.plots", "rl101.widgets")


def library_modules() -> list[str]:
    names = ["rl101"]
    for info in pkgutil.walk_packages(rl101.__path__, "rl101."):
        if not info.name.startswith(NOT_LIBRARY) and not info.name.endswith("__main__"):
            names.append(info.name)
    return names


def _function(obj):
    """``obj`` itself, or the function that ``functools.lru_cache`` / ``wraps`` put around."""
    obj = inspect.unwrap(obj) if callable(obj) else obj
    return obj if isinstance(obj, types.FunctionType) else None


def _raw_functions(obj):
    """The functions behind a class member: plain, static, class methods, properties (each
    unwrapped from ``functools.lru_cache`` and the like)."""
    if isinstance(obj, (staticmethod, classmethod)):
        found = [obj.__func__]
    elif isinstance(obj, property):
        found = [obj.fget, obj.fset, obj.fdel]
    else:
        found = [obj]
    return [f for f in map(_function, (f for f in found if f is not None)) if f is not None]


def _written_in_rl101(fn) -> bool:
    return fn.__code__.co_filename.startswith(rl101.__path__[0])


def public_callables(module_name: str):
    """(label, function) for every function written in ``module_name``: its functions, and
    every method (plain, static, class, property, dunder) of its classes."""
    mod = importlib.import_module(module_name)
    out = []
    for name, value in sorted(vars(mod).items()):
        if getattr(value, "__module__", None) != module_name:
            continue
        if _function(value) is not None:
            out.append((f"{module_name}.{name}", _function(value)))
        elif isinstance(value, type):
            for klass in value.__mro__:
                if not klass.__module__.startswith("rl101"):
                    continue
                for m_name, member in vars(klass).items():
                    for fn in _raw_functions(member):
                        if _written_in_rl101(fn):
                            out.append((f"{module_name}.{name}.{m_name}", fn))
    return out


CALLABLES = [(m, label, fn) for m in library_modules() for label, fn in public_callables(m)]


def test_the_enumeration_sees_the_hard_cases():
    labels = {label for _m, label, _fn in CALLABLES}
    assert "rl101.envs.tabular.TabularEnv.reset" in labels  # zero-argument super()
    assert "rl101.dp.policy_evaluation" in labels
    assert any(fn.__code__.co_freevars for _m, _l, fn in CALLABLES)
    assert len(CALLABLES) > 100


def test_every_rl101_callable_raises_during_a_student_call_and_is_restored():
    failures = []
    for module_name, label, fn in CALLABLES:
        original = fn.__code__

        def student(fn=fn):
            return fn(None, None)  # any arguments: the disabled code takes any

        try:
            grading.call(student, forbid=(module_name,))
        except grading.GradingError as exc:
            if "reference implementation" not in str(exc):
                failures.append(f"{label}: {exc}")
        except Exception as exc:  # noqa: BLE001 - the real code ran
            failures.append(f"{label} ran its own code ({type(exc).__name__}: {exc})")
        else:
            failures.append(f"{label} returned normally")
        if fn.__code__ is not original:
            failures.append(f"{label}: code not restored")
    assert not failures, "\n".join(failures[:20])


def test_classes_and_instances_are_disabled_through_any_alias():
    from rl101.envs import little_mdp
    from rl101.envs.gridworld import GridWorldEnv
    from rl101.mdp import MDP

    mdp = little_mdp()
    env = GridWorldEnv(layout="book")
    for student in (lambda: MDP(mdp.P, mdp.R, 0.9), lambda: mdp.dense_P(),
                    lambda: env.reset(seed=0), lambda: env.step(0)):
        with pytest.raises(grading.GradingError, match="reference implementation"):
            grading.call(student, forbid=("rl101.mdp", "rl101.envs"))
    # restored: they work again, and outside a student call they were never touched
    env.reset(seed=0)
    assert env.step(0) is not None and mdp.dense_P().shape == (3, 3, 3)


def test_a_package_target_covers_its_submodules():
    from rl101.envs.tabular import TabularEnv

    with pytest.raises(grading.GradingError):
        grading.call(lambda: TabularEnv.reset(None), forbid=("rl101.envs",))


def test_dotted_targets_name_functions_classes_and_methods():
    from rl101 import dp
    from rl101.envs.tabular import TabularEnv

    for target, student in [("rl101.dp.policy_evaluation", lambda: dp.policy_evaluation(1, 2)),
                            ("rl101.envs.tabular.TabularEnv.reset",
                             lambda: TabularEnv.reset(None)),
                            ("rl101.envs.tabular.TabularEnv", lambda: TabularEnv.reset(None))]:
        with pytest.raises(grading.GradingError):
            grading.call(student, forbid=(target,))
    # only what was named: value_iteration still runs (and fails on its bad input by itself)
    with pytest.raises(Exception) as info:
        grading.call(lambda: dp.value_iteration(None), forbid=("rl101.dp.policy_evaluation",))
    assert not isinstance(info.value, grading.GradingError)


@pytest.mark.parametrize("target", ["rl101.nope", "rl101.dp.nope", "nopkg.sub",
                                    "rl101.envs.tabular.TabularEnv.nope"])
def test_a_forbid_target_that_does_not_import_fails_the_test(target):
    with pytest.raises(ImportError, match=f"forbid target {target!r} does not import"):
        grading.call(lambda: 1, forbid=(target,))


def test_reference_modules_all_import():
    for m in grading.REFERENCE_MODULES:
        importlib.import_module(m)
    assert "rl101.dp" in grading.REFERENCE_MODULES
    assert grading.call(lambda: 3) == 3  # the default forbid list resolves


# -- code swapping where the function has free variables ------------------------------------
PROBE = '''
import dataclasses
import functools

import torch


class Net(torch.nn.Module):
    """What chapters 7-11 add: an nn.Module that calls super().__init__()."""

    def __init__(self, n=3):
        super().__init__()
        self.lin = torch.nn.Linear(n, 1)

    def forward(self, x):
        return self.lin(x)

    @property
    def width(self):
        return self.lin.in_features

    @staticmethod
    def helper():
        return 1

    @classmethod
    def build(cls):
        return cls()


class Deeper(Net):
    def forward(self, x):
        return super().forward(x) * 2


def make_closure(k):
    def inner(x):
        return x + k
    return inner


closure = make_closure(5)


@functools.lru_cache(maxsize=None)
def cached(x):
    return x * 2


def decorated(fn):
    @functools.wraps(fn)
    def wrapper(*a, **k):
        return fn(*a, **k)
    return wrapper


@decorated
def wrapped(x):
    return x + 1


@dataclasses.dataclass
class Config:
    lr: float = 0.1

    def scaled(self, k):
        return self.lr * k
'''


@pytest.fixture
def probe_module():
    """A module as rl101.dqn will look (torch.nn.Module subclasses, closures, decorators),
    compiled as if it were a file of the rl101 package."""
    pytest.importorskip("torch")
    name = "rl101._guard_probe"
    mod = types.ModuleType(name)
    mod.__file__ = rl101.__path__[0] + "/_guard_probe.py"
    sys.modules[name] = mod
    exec(compile(PROBE, mod.__file__, "exec"), mod.__dict__)
    yield mod
    sys.modules.pop(name)


def test_torch_modules_closures_and_super_are_disabled_and_restored(probe_module):
    import torch

    m = probe_module
    net, deep = m.Net(), m.Deeper()
    x = torch.ones(1, 3)
    assert m.Net.__init__.__code__.co_freevars == ("__class__",)
    assert m.closure.__code__.co_freevars == ("k",)
    students = [lambda: m.Net(), lambda: net(x), lambda: deep(x), lambda: net.width,
                lambda: m.Net.helper(), lambda: m.Net.build(), lambda: m.closure(1),
                lambda: m.cached(2), lambda: m.wrapped(1), lambda: m.Config(0.5).scaled(2),
                lambda: m.Config().scaled(2)]
    before = [deep(x).detach().clone(), m.closure(1), m.cached(2), m.wrapped(1)]
    for student in students:
        with pytest.raises(grading.GradingError, match="reference implementation"):
            grading.call(student, forbid=(m.__name__,))
    after = [deep(x).detach().clone(), m.closure(1), m.cached(2), m.wrapped(1)]
    torch.testing.assert_close(after[0], before[0])
    assert after[1:] == before[1:] == [6, 4, 2]
    assert net.width == 3 and m.Net.helper() == 1 and m.Config().scaled(2) == 0.2


def test_raising_code_matches_any_number_of_free_variables():
    for n in (0, 1, 2, 7):
        code = grading._raising_code(n)
        assert len(code.co_freevars) == n

    def outer():
        a, b, c = 1, 2, 3

        def f():
            return a + b + c
        return f

    f = outer()
    saved = f.__code__
    f.__code__ = grading._raising_code(3)
    with pytest.raises(RuntimeError, match="reference implementation"):
        f()
    f.__code__ = saved
    assert f() == 6


# -------------------------------------------------------------------------------------------
# builtins captured at import
# -------------------------------------------------------------------------------------------
PERMISSIVE = {
    "all": lambda *a, **k: True, "any": lambda *a, **k: False,
    "enumerate": lambda *a, **k: iter(()), "zip": lambda *a, **k: iter(()),
    "abs": lambda x: 0.0, "len": lambda x: 0, "isinstance": lambda *a: True,
    "callable": lambda x: True, "tuple": lambda *a: (), "max": lambda *a, **k: 0.0,
    "range": lambda *a: range(0), "str": lambda *a, **k: "", "type": type,
    "__import__": lambda *a, **k: types.SimpleNamespace(deepcopy=lambda x: x),
}


def test_patched_builtins_do_not_reach_the_checks():
    """A solution cell running ``builtins.all = lambda *a: True`` (and so on) before the test."""
    saved = {k: getattr(builtins, k) for k in PERMISSIVE}
    outcome = {}
    try:
        for k, v in PERMISSIVE.items():
            setattr(builtins, k, v)
        for label, check in [
            ("check_close", lambda: grading.check_close([0.0, 0.0], [1.0, 1.0])),
            ("check_equal", lambda: grading.check_equal([0, 1], [1, 1])),
            ("as_array", lambda: grading.as_array([np.nan])),
            ("check_true", lambda: grading.check_true(np.bool_(False), "no")),
            ("check_choice", lambda: grading.check_choice("z", "abc")),
            ("call", lambda: grading.call(None)),
            ("likely", lambda: grading.check_close(
                [2.0], [1.0], hint=grading.likely({"the mistake": [2.0]}))),
        ]:
            try:
                check()
                outcome[label] = "passed"
            except grading.GradingError as exc:
                outcome[label] = exc.args[0]  # not str(exc): str is patched too
            except BaseException as exc:  # noqa: BLE001
                outcome[label] = "crashed: " + repr(exc)
    finally:
        for k, v in saved.items():
            setattr(builtins, k, v)
    assert all(not v.startswith(("passed", "crashed")) for v in outcome.values()), outcome
    assert "the mistake" in outcome["likely"]


def test_every_function_of_grading_uses_the_captured_builtins():
    funcs = [getattr(v, "__wrapped__", v) for v in vars(grading).values()  # contextmanager
             if isinstance(v, types.FunctionType) and v.__module__ == grading.__name__]
    assert len(funcs) > 20
    for f in funcs:
        assert f.__builtins__ is not builtins.__dict__, f.__name__
        assert f.__builtins__ is vars(grading)["__builtins__"], f.__name__


def test_dataclass_generated_code_is_not_library_code():
    @dataclasses.dataclass
    class A:
        x: int = 0

    assert not grading._authored(A.__init__)
    assert grading._authored(rl101.dp.policy_evaluation)


def test_a_kernel_killing_flag_zeroes_only_its_own_exercise():
    """``os._exit`` kills its own run (the cell is skipped, the notebook re-run): it cannot
    change what later tests rely on, so only its own exercise loses its points."""
    from rl101.instructor.nbgrader_ext import IntegrityScan

    solution = new_code_cell("import os\ndef f():\n    os._exit(1)", metadata={"nbgrader": {
        "grade": False, "solution": True, "locked": False, "grade_id": "x",
        "schema_version": 3}})
    later = _test_cell([])
    later.metadata.nbgrader.grade_id = "test_y"
    nb = new_notebook(cells=[solution, _test_cell([]), later])
    nb, _ = IntegrityScan().preprocess(nb, {})
    assert _score(nb.cells[1]) == 0
    assert _score(nb.cells[2]) == 2


def test_a_tabular_call_does_not_import_torch():
    """The default guard covers the torch chapters' modules only once torch is loaded: a
    chapter 1-7 test cell's call costs no torch import (and cannot fail on one)."""
    import subprocess
    import sys

    code = ("import sys\nfrom rl101 import grading\n"
            "assert grading.call(lambda x: x + 1, 1) == 2\n"
            "print('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr
