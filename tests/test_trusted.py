"""The data-only boundary between the tests and the student's kernel (DESIGN hard rule 4).

``rl101.instructor.trusted`` (the grading process) talks to ``rl101._remote`` (the kernel).
These tests run both ends in one process through a loopback transport that does what the real
one does to the bytes (a pickle one way, JSON the other), so the protocol is tested without a
kernel; the real kernel, sandbox and nbgrader are exercised by tests/test_exercises.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rl101 import _remote
from rl101.instructor import trusted as tr


class Loopback:
    """A transport whose kernel is this process; ``ns`` is the kernel's user namespace."""

    def __init__(self, ns):
        self.ns = ns
        self.closed = 0

    def exchange(self, raw, timeout):
        payload = _remote._answer(raw)
        return json.loads(json.dumps(payload, allow_nan=False))  # exactly what crosses

    def close(self):
        self.closed += 1


@pytest.fixture(autouse=True)
def _in_process_checks_stay_on():
    """TrustedCells switches assert_pristine off for the grading process; pytest's is not one."""
    from rl101 import grading

    yield
    grading._TRUSTED_PROCESS[0] = False


@pytest.fixture
def kernel(monkeypatch):
    ns: dict = {}
    monkeypatch.setattr(_remote, "_lookup", lambda name: (name in ns, ns.get(name)))
    return ns


@pytest.fixture
def link(kernel):
    return tr.Link(Loopback(kernel))


def _roundtrip(value, link=None):
    return tr.decode(json.loads(json.dumps(_remote._Encoder().encode(value))), link)


def test_data_round_trips_as_plain_values():
    value = {"a": [1, 2.5, None, True, "x"], "t": (1, (2, 3)), 3: {1, 2},
             "arr": np.arange(6, dtype=np.int32).reshape(2, 3), "f": np.float32(1.5),
             "b": np.bool_(True), "big": 2**70, "nan": float("nan"), "s": np.array(["a", "bc"])}
    out = _roundtrip(value)
    assert out["a"] == [1, 2.5, None, True, "x"] and out["t"] == (1, (2, 3)) and out[3] == {1, 2}
    assert out["arr"].dtype == np.int32 and out["arr"].shape == (2, 3)
    np.testing.assert_array_equal(out["arr"], value["arr"])
    assert type(out["f"]) is np.float32 and out["f"] == 1.5
    assert type(out["b"]) is np.bool_ and out["b"]
    assert out["big"] == 2**70 and np.isnan(out["nan"])
    assert out["s"].tolist() == ["a", "bc"]


def test_subclasses_arrive_as_the_plain_type():
    """An object that "equals everything" cannot cross: a float or list subclass is sent as
    the plain type, whatever its methods say."""
    class Equal(float):
        def __eq__(self, other):
            return True

    class Sneaky(list):
        pass

    out = _roundtrip([Equal(0.0), Sneaky([1])])
    assert type(out[0]) is float and out[0] != 1.0
    assert type(out[1]) is list


def test_tensors_cross_with_dtype_shape_and_grad_flag():
    t = torch.arange(6, dtype=torch.float64).reshape(2, 3).requires_grad_()
    out = _roundtrip({"t": t, "i": torch.tensor([1, 2]), "h": torch.ones(2, dtype=torch.float16)})
    assert out["t"].dtype == torch.float64 and out["t"].shape == (2, 3) and out["t"].requires_grad
    torch.testing.assert_close(out["t"].detach(), t.detach())
    assert out["i"].dtype == torch.int64 and out["h"].dtype == torch.float16


@pytest.mark.parametrize("payload", [
    [1, 2],                                               # untagged list
    {"$": "pickle", "b64": "gASVAAAAAAAAAAB9lC4="},        # no such thing
    {"$": "nd", "dtype": "|O", "shape": [1], "b64": "AAAAAAAAAAA="},   # object dtype
    {"$": "nd", "dtype": "<f8", "shape": [3], "b64": "AAAAAAAAAAA="},  # too few bytes
    {"$": "nd", "dtype": "<f8", "shape": [-1], "b64": ""},
    {"$": "ntuple", "name": "X", "fields": ["__class__"], "v": [1]},
    {"$": "handle", "id": 1, "callable": True},           # a handle where only data goes
    {"$": "tensor", "dtype": "__import__", "npdtype": "<f8", "shape": [], "b64": "AAAAAAAAAAA="},
])
def test_decoder_refuses_what_is_not_data(payload):
    with pytest.raises(tr.BadReply):
        tr.decode(payload, None)


def test_a_student_function_is_called_through_a_handle(link, kernel):
    def policy_value(P, gamma):
        return np.asarray(P).sum(axis=1) * gamma

    kernel["policy_value"] = policy_value
    kernel["answer"] = "b"
    found = link.resolve(["policy_value", "answer", "missing"])
    assert set(found) == {"policy_value", "answer"} and found["answer"] == "b"
    fn = found["policy_value"]
    assert isinstance(fn, tr.RemoteCallable) and fn.__name__ == "policy_value"
    np.testing.assert_allclose(fn(np.ones((2, 3)), 0.5), [1.5, 1.5])


def test_objects_stay_in_the_kernel_behind_handles(link, kernel):
    class Buffer:
        def __init__(self, n):
            self.items = []
            self.n = n

        def add(self, x):
            self.items.append(x)

        def __len__(self):
            return len(self.items)

        def __iter__(self):
            return iter(self.items)

    kernel["Buffer"] = Buffer
    B = link.resolve(["Buffer"])["Buffer"]
    buf = B(3)
    assert isinstance(buf, tr.Remote) and not isinstance(buf, Buffer)
    buf.add(1.5)
    buf.add(2.5)
    assert len(buf) == 2 and buf.n == 3 and list(buf) == [1.5, 2.5] and buf.items == [1.5, 2.5]
    with pytest.raises(AttributeError):
        buf.n = 4                      # the test cannot be tricked into writing through it


def test_a_handle_passed_back_is_the_kernel_object(link, kernel):
    kernel["make"] = lambda: {"x": object()}["x"]
    kernel["same"] = lambda a, b: a is b
    found = link.resolve(["make", "same"])
    obj = found["make"]()
    assert found["same"](obj, obj) is True


def test_exceptions_come_back_as_type_and_message(link, kernel):
    def bad(x):
        raise ValueError("gamma must lie in [0, 1]")

    def singular(x):
        raise np.linalg.LinAlgError("Singular matrix")

    kernel.update(bad=bad, singular=singular)
    found = link.resolve(["bad", "singular"])
    with pytest.raises(ValueError, match="gamma must lie") as info:
        found["bad"](1)
    assert isinstance(info.value, tr.StudentError)
    with pytest.raises(np.linalg.LinAlgError):
        found["singular"](1)


def test_in_place_changes_are_written_back(link, kernel):
    def update(w, rng, log):
        w += 1.0
        log.append(float(rng.random()))

    kernel["update"] = update
    fn = link.resolve(["update"])["update"]
    w, rng, log = np.zeros(3), np.random.default_rng(0), []
    fn(w, rng, log)
    np.testing.assert_allclose(w, 1.0)
    assert log == [float(np.random.default_rng(0).random())]
    assert rng.random() == pytest.approx(np.random.default_rng(0).random(2)[1])


def test_read_only_arrays_stay_read_only(link, kernel):
    def scale(w):
        w *= 2.0
        return w

    kernel["scale"] = scale
    fn = link.resolve(["scale"])["scale"]
    w = np.ones(3)
    w.setflags(write=False)
    with pytest.raises(ValueError, match="read-only"):
        fn(w)


def test_gradients_flow_back_through_a_student_loss(link, kernel):
    """The Jacobian sent with a tensor result makes backward() here give the gradients of the
    student's graph: into tensor arguments and into a network's parameters."""
    def loss(log_prob, value, target, net):
        adv = (target - value).detach()
        return -(adv * log_prob).mean() + ((target - value) ** 2).mean() + net(value[:, None]).sum()

    kernel["loss"] = loss
    fn = link.resolve(["loss"])["loss"]
    net = torch.nn.Linear(1, 2).double()
    lp = torch.tensor([-1.0, -2.0], dtype=torch.float64, requires_grad=True)
    v = torch.tensor([0.5, 1.0], dtype=torch.float64, requires_grad=True)
    G = torch.tensor([1.5, 0.0], dtype=torch.float64)
    out = fn(lp, v, G, net)
    out.backward()
    # the same in-process
    lp2, v2 = lp.detach().clone().requires_grad_(), v.detach().clone().requires_grad_()
    net2 = torch.nn.Linear(1, 2).double()
    net2.load_state_dict(net.state_dict())
    ref = loss(lp2, v2, G, net2)
    ref.backward()
    torch.testing.assert_close(out.detach(), ref.detach())
    torch.testing.assert_close(lp.grad, lp2.grad)
    torch.testing.assert_close(v.grad, v2.grad)
    torch.testing.assert_close(net.weight.grad, net2.weight.grad)
    # a target computed without a graph has none
    kernel["target"] = lambda x: (x * 2).detach()
    assert not link.resolve(["target"])["target"](v).requires_grad


def test_a_network_trained_in_the_kernel_comes_back(link, kernel):
    def step(net, opt, x):
        opt.zero_grad()
        net(x).pow(2).sum().backward()
        opt.step()

    kernel["step"] = step
    fn = link.resolve(["step"])["step"]
    net = torch.nn.Linear(2, 1)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    before = net.weight.detach().clone()
    fn(net, opt, torch.ones(4, 2))
    assert not torch.equal(before, net.weight.detach()), "the optimiser step came back"
    assert net.weight.grad is not None


def test_repeat_shares_the_generator(link, kernel):
    kernel["draw"] = lambda rng: int(rng.integers(10))
    fn = link.resolve(["draw"])["draw"]
    rng = np.random.default_rng(5)
    got = link.repeat(object.__getattribute__(fn, "_rl101_id"), 20, (rng,), {})
    ref = np.random.default_rng(5)
    assert got == [int(ref.integers(10)) for _ in range(20)]


def test_loaded_names_are_the_cells_free_names():
    src = ("def helper_(x_):\n    return student_fn(x_) + np.ones(1)\n"
           "for case_ in range(3):\n    out_ = helper_(case_)\n"
           "import math\nlam_ = lambda y_: other_fn(y_)\n")
    assert tr.loaded_names(src) == {"student_fn", "np", "range", "other_fn"}


def test_trusted_cells_see_kernel_names_afresh(link, kernel):
    cells = tr.TrustedCells(link)
    kernel["f"] = lambda: 1
    printed, exc = cells.run("def check_():\n    return f()\nprint(check_())", label="t1",
                             timeout=10)
    assert exc is None and printed.strip() == "1"
    kernel["f"] = lambda: 2                 # a later solution cell rebinds f
    printed, exc = cells.run("print(check_())", label="t2", timeout=10)
    assert exc is None and printed.strip() == "2"
    del kernel["f"]
    printed, exc = cells.run("print(check_())", label="t3", timeout=10)
    assert isinstance(exc, NameError)


def test_an_aliased_target_network_comes_back_aliased(link, kernel):
    """A target network that shares the online network's tensors in the kernel shares them
    here too: the test that trains the online network on sees the target move."""
    def alias(target, online):
        for pt, p in zip(target.parameters(), online.parameters(), strict=True):
            pt.data = p.data

    def copy(target, online):
        with torch.no_grad():
            for pt, p in zip(target.parameters(), online.parameters(), strict=True):
                pt.copy_(p)

    kernel.update(alias=alias, copy=copy)
    found = link.resolve(["alias", "copy"])
    for name, shared in (("alias", True), ("copy", False)):
        target, online = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
        found[name](target, online)
        torch.testing.assert_close(target.weight, online.weight)
        with torch.no_grad():
            online.weight.add_(1.0)
        assert torch.equal(target.weight, online.weight) is shared, name
