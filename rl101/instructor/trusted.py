"""The trusted side of grading: test cells run here, the student's code behind a data boundary.

Hard rule 4 of the design notes: student code never shares an interpreter with the tests.
During ``nbgrader autograde`` (:class:`rl101.instructor.nbgrader_ext.TwoProcessExecute`) the
notebook's cells go to two places:

* the **solution cells** (and the locked set-up cells) run in the sandboxed kernel, as the
  student wrote them;
* the **test cells** (and the set-up cells again) run here, in the grading process, in a
  namespace of their own (:class:`TrustedCells`). A name a test cell uses that this side does
  not define is looked up in the kernel: a value that is data (numbers, strings, lists, dicts,
  arrays, tensors) arrives as a copy, anything else (the student's functions, classes, replay
  buffers, trained agents) as a :class:`Remote` handle, whose calls are requests to the kernel.

What crosses from the kernel is JSON (see :mod:`rl101._remote`): decoded here by
:func:`decode`, which builds only plain Python values, numpy arrays of numeric, boolean or
string dtype, torch tensors and handles; nothing the kernel sends is unpickled, evaluated or
imported. What goes the other way (arguments: arrays, environments, generators, networks) is a
pickle made here. No hidden test, reference result or expected value is ever sent: the test
computes them here, calls the student's function with the inputs only, and compares here.

So the tricks that work inside one interpreter have nothing to act on: input transformers and
trace hooks in the kernel see only the requests (arguments), frames and code objects of the
tests do not exist there, patched libraries there do not patch the ones here, and the kernel
cannot import the reference implementations (:mod:`rl101.instructor.kernel_view`).
"""

from __future__ import annotations

import ast
import base64
import builtins
import contextlib
import io
import keyword
import time
from collections import namedtuple
from typing import Any

import cloudpickle
import numpy as np

from rl101 import _remote

#: dtypes an array from the kernel may have (numeric and boolean)
_ARRAY_KINDS = frozenset("biufc")
#: the largest reply accepted from the kernel (characters of JSON)
MAX_REPLY_CHARS = 512 * 2**20


class KernelTimeout(Exception):
    """The student's code did not answer before the cell's time limit."""


class KernelDied(Exception):
    """The kernel died while it ran the student's code."""


class BadReply(Exception):
    """The kernel's reply is not what the protocol allows."""


class StudentError(Exception):
    """An exception raised by the student's code in the kernel (its type name and message)."""

    remote_type = "Exception"

    def __str__(self):
        return self.args[0] if self.args else ""


# exception types a student's code may raise that tests catch by type
_KNOWN_ERRORS: dict[str, type[BaseException]] = {
    f"builtins.{name}": obj for name, obj in vars(builtins).items()
    if isinstance(obj, type) and issubclass(obj, Exception)
}
_KNOWN_ERRORS["numpy.linalg.LinAlgError"] = np.linalg.LinAlgError
_KNOWN_ERRORS["numpy.linalg._linalg.LinAlgError"] = np.linalg.LinAlgError
_KNOWN_ERRORS["numpy.linalg.linalg.LinAlgError"] = np.linalg.LinAlgError
_ERROR_CLASSES: dict[str, type] = {}


def student_error(info: dict) -> BaseException:
    """The exception to raise here for a student's exception ``info`` (type name, message):
    an instance of a class derived from :class:`StudentError` and, where the type is a known
    one (``ValueError``, ``LinAlgError``), from that type too, so that tests can catch it."""
    qual = str(info.get("type", ""))
    name = str(info.get("name", "Exception"))
    if not name.isidentifier():
        name = "Exception"
    base = _KNOWN_ERRORS.get(qual)
    key = qual if base is not None else name
    cls = _ERROR_CLASSES.get(key)
    if cls is None:
        bases = (StudentError,) if base is None or base is Exception else (StudentError, base)
        try:
            cls = type(name, bases, {"remote_type": qual, "__str__": StudentError.__str__})
        except TypeError:  # a layout conflict between the bases
            cls = type(name, (StudentError,), {"remote_type": qual})
        _ERROR_CLASSES[key] = cls
    msg = str(info.get("msg", ""))
    exc = cls.__new__(cls)
    Exception.__init__(exc, msg)
    return exc


# -------------------------------------------------------------------------------------------
# decoding what the kernel sends
# -------------------------------------------------------------------------------------------
def _bytes(text) -> bytes:
    if not isinstance(text, str):
        raise BadReply("binary data must be base64 text")
    return base64.b64decode(text.encode("ascii"), validate=True)


def _dtype(text) -> np.dtype:
    if not isinstance(text, str) or len(text) > 8:
        raise BadReply(f"bad dtype {text!r}")
    dt = np.dtype(text)
    if dt.kind not in _ARRAY_KINDS or dt.hasobject:
        raise BadReply(f"dtype {text!r} is not numeric")
    return dt


def _shape(value) -> tuple[int, ...]:
    if not isinstance(value, list) or len(value) > 32 or not all(
            type(n) is int and 0 <= n < 2**40 for n in value):
        raise BadReply(f"bad shape {value!r}")
    return tuple(value)


def _ndarray(obj: dict) -> np.ndarray:
    dt, shape = _dtype(obj.get("dtype")), _shape(obj.get("shape"))
    data = _bytes(obj.get("b64"))
    if len(data) != int(np.prod(shape, dtype=np.int64)) * dt.itemsize:
        raise BadReply("array data does not match its shape")
    return np.frombuffer(data, dtype=dt).reshape(shape).copy()


def _float(text) -> float:
    if text not in ("nan", "inf", "-inf") and not isinstance(text, str):
        raise BadReply("bad float")
    return float(text)


_NAMEDTUPLES: dict[tuple, type] = {}


def _namedtuple(name, fields) -> type:
    if not (isinstance(name, str) and name.isidentifier() and not keyword.iskeyword(name)):
        name = "Record"
    if not (isinstance(fields, list) and all(isinstance(f, str) and f.isidentifier()
                                             and not keyword.iskeyword(f)
                                             and not f.startswith("_") for f in fields)):
        raise BadReply("bad named-tuple fields")
    key = (name, tuple(fields))
    if key not in _NAMEDTUPLES:
        _NAMEDTUPLES[key] = namedtuple(name, fields)
    return _NAMEDTUPLES[key]


def decode(obj, link: Link | None = None, *, leaves=(), depth: int = 0):
    """A value the kernel sent (JSON), as plain Python, numpy and torch values and handles.

    ``leaves`` are the tensors of this side that the call's arguments were made from (see
    :func:`rl101._remote.grad_leaves`): a tensor that comes with a Jacobian against them is
    rebuilt so that its gradient flows back into them.
    """
    if depth > _remote.MAX_DEPTH + 2:
        raise BadReply("nested too deeply")
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, list):
        raise BadReply("untagged list")
    if not isinstance(obj, dict):
        raise BadReply(f"unexpected {type(obj).__name__}")
    tag = obj.get("$")

    def items(key="v"):
        values = obj.get(key)
        if not isinstance(values, list):
            raise BadReply(f"{tag} without items")
        return [decode(v, link, leaves=leaves, depth=depth + 1) for v in values]

    if tag == "list":
        return items()
    if tag == "tuple":
        return tuple(items())
    if tag == "set":
        return set(items())
    if tag == "frozenset":
        return frozenset(items())
    if tag == "dict":
        keys, values = items("k"), items("v")
        if len(keys) != len(values):
            raise BadReply("dict keys and values differ in number")
        return dict(zip(keys, values, strict=True))
    if tag == "ntuple":
        values = items()
        cls = _namedtuple(obj.get("name"), obj.get("fields"))
        if len(values) != len(cls._fields):
            raise BadReply("named tuple of the wrong length")
        return cls(*values)
    if tag == "int":
        text = obj.get("v")
        if not isinstance(text, str) or len(text) > 5000:
            raise BadReply("bad int")
        return int(text)
    if tag == "float":
        return _float(obj.get("v"))
    if tag == "complex":
        return complex(float(obj.get("re")), float(obj.get("im")))
    if tag == "bytes":
        return _bytes(obj.get("b64"))
    if tag == "range":
        start, stop, step = obj.get("v")
        if not all(type(x) is int for x in (start, stop, step)):
            raise BadReply("bad range")
        return range(start, stop, step)
    if tag == "nd":
        return _ndarray(obj)
    if tag == "ndstr":
        values = obj.get("v")
        if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
            raise BadReply("bad string array")
        return np.array(values, dtype=str).reshape(_shape(obj.get("shape")))
    if tag == "ndobj":
        shape = _shape(obj.get("shape"))
        values = items()
        out = np.empty(len(values), dtype=object)
        out[:] = values
        return out.reshape(shape)
    if tag == "npscalar":
        dt = _dtype(obj.get("dtype"))
        data = _bytes(obj.get("b64"))
        if len(data) != dt.itemsize:
            raise BadReply("bad numpy scalar")
        return np.frombuffer(data, dtype=dt)[0]
    if tag == "tensor":
        return _tensor(obj, leaves)
    if tag == "handle":
        if link is None:
            raise BadReply("a handle where only data is allowed")
        hid = obj.get("id")
        if type(hid) is not int:
            raise BadReply("bad handle")
        type_name = str(obj.get("type", "object"))[:200]
        if obj.get("callable") is True:
            return RemoteCallable(link, hid, type_name, str(obj.get("name", ""))[:200])
        return Remote(link, hid, type_name)
    raise BadReply(f"unknown tag {tag!r}")


def _tensor(obj: dict, leaves):
    import torch

    arr = _ndarray({"dtype": obj.get("npdtype"), "shape": obj.get("shape"),
                    "b64": obj.get("b64")})
    name = obj.get("dtype")
    dtype = getattr(torch, name, None) if isinstance(name, str) and name.isidentifier() else None
    if not isinstance(dtype, torch.dtype):
        raise BadReply(f"bad tensor dtype {name!r}")
    value = torch.from_numpy(arr).to(dtype)
    jac = obj.get("jac")
    if jac and leaves and (value.is_floating_point() or value.is_complex()):
        extra = None
        n_out = value.numel()
        for entry in jac:
            i = entry.get("leaf") if isinstance(entry, dict) else None
            if type(i) is not int or not 0 <= i < len(leaves):
                raise BadReply("bad Jacobian leaf")
            leaf = leaves[i]
            J = torch.from_numpy(_ndarray(entry)).to(torch.float64)
            if tuple(J.shape) != (*value.shape, *leaf.shape):
                raise BadReply("Jacobian of the wrong shape")
            delta = (leaf - leaf.detach()).to(torch.float64)  # 0, with d delta / d leaf = 1
            term = (J.reshape(n_out, -1) * delta.reshape(1, -1)).sum(dim=1).reshape(value.shape)
            extra = term if extra is None else extra + term
        if extra is not None:
            return value + extra.to(value.dtype)
    if obj.get("rg") is True and (value.is_floating_point() or value.is_complex()):
        value.requires_grad_(True)
    return value


# -------------------------------------------------------------------------------------------
# the link to the kernel, and the handles
# -------------------------------------------------------------------------------------------
class _Pickler(cloudpickle.CloudPickler):
    """Pickles the arguments for the kernel: handles become references to kernel objects,
    tensors that are not leaves of a graph are sent as leaves (their gradient comes back)."""

    def reducer_override(self, obj):
        if isinstance(obj, Remote):
            return _remote._handle, (object.__getattribute__(obj, "_rl101_id"),)
        torch = _torch_if_loaded()
        if torch is not None and isinstance(obj, torch.Tensor) and obj.grad_fn is not None:
            return _leaf_copy, (obj.detach().clone(), bool(obj.requires_grad))
        return super().reducer_override(obj)


def _leaf_copy(t, requires_grad):
    return t.requires_grad_(requires_grad)


def _torch_if_loaded():
    import sys

    return sys.modules.get("torch")


class Link:
    """Requests to one kernel through ``transport``.

    ``transport.exchange(raw_request, timeout)`` delivers a pickled request to
    :mod:`rl101._remote` in the kernel and returns the reply payload (a dict decoded from JSON),
    or raises :class:`KernelTimeout` / :class:`KernelDied`; ``transport.close()`` ends a cell's
    requests. ``budget`` (seconds, or ``None``) is what the current cell's requests may take in
    all: the student's code is charged for the time the kernel takes to answer, not for the
    test's own work between the requests (reference solutions, comparisons).
    """

    def __init__(self, transport):
        self.transport = transport
        self.budget: float | None = None
        self.calls = 0

    def close(self) -> None:
        self.transport.close()

    def request(self, op: str, *, leaves=(), **fields) -> dict:
        blob = io.BytesIO()
        _Pickler(blob, protocol=5).dump({"op": op, **fields})
        timeout = self.budget
        if timeout is not None and timeout <= 0:
            raise KernelTimeout("the cell's time limit was reached")
        self.calls += 1
        start = time.monotonic()
        try:
            payload = self.transport.exchange(blob.getvalue(), timeout)
        finally:
            if self.budget is not None:
                self.budget -= time.monotonic() - start
        if not isinstance(payload, dict):
            raise BadReply("the kernel's reply is not a JSON object")
        if "raise" in payload:
            info = payload["raise"]
            raise student_error(info if isinstance(info, dict) else {})
        return payload

    def value(self, op: str, **fields):
        payload = self.request(op, **fields)
        return decode(payload.get("ok"), self)

    def resolve(self, names: list[str]) -> dict[str, Any]:
        """The kernel's values of ``names`` (those the kernel defines)."""
        found = self.value("resolve", names=list(names))
        if not isinstance(found, dict) or not all(isinstance(k, str) for k in found):
            raise BadReply("bad answer to a name lookup")
        return {k: v for k, v in found.items() if k in names}

    def call(self, hid: int, args, kwargs, method: str | None = None):
        """Call a kernel object (or its ``method``) with ``args``; returns the result as data
        (or a handle) and writes in-place changes of the arguments back into them."""
        bundle = {"args": list(args), "kwargs": dict(kwargs)}
        leaves = _remote.grad_leaves(bundle)
        readonly = [list(path) for path, obj in _remote.walk(bundle)
                    if isinstance(obj, np.ndarray) and not obj.flags.writeable]
        fields = {"id": hid, "args": bundle["args"], "kwargs": bundle["kwargs"],
                  "readonly": readonly}
        if method is not None:
            fields["name"] = method
        payload = self.request("method" if method is not None else "call", **fields)
        result = decode(payload.get("ok"), self, leaves=leaves)
        for entry in payload.get("writeback", ()) or ():
            _apply_writeback(bundle, entry, self)
        for entry in payload.get("aliases", ()) or ():
            _apply_alias(bundle, entry)
        return result


    def repeat(self, hid: int, n: int, args, kwargs) -> list:
        """``[f(*args, **kwargs) for _ in range(n)]`` in the kernel, in one request, with the
        same argument objects in every call (a shared ``rng`` advances from call to call)."""
        bundle = {"args": list(args), "kwargs": dict(kwargs)}
        payload = self.request("repeat", id=hid, n=int(n), args=bundle["args"],
                               kwargs=bundle["kwargs"])
        result = decode(payload.get("ok"), self)
        for entry in payload.get("writeback", ()) or ():
            _apply_writeback(bundle, entry, self)
        if not isinstance(result, list) or len(result) != n:
            raise BadReply("repeat: not one result per call")
        return result


def _apply_alias(bundle: dict, entry) -> None:
    """Make a network parameter share the storage of another, as it does in the kernel (see
    :func:`rl101._remote.aliases`)."""
    torch = _torch_if_loaded()
    if torch is None:
        return
    if not (isinstance(entry, list) and len(entry) == 4 and isinstance(entry[0], list)
            and isinstance(entry[2], list) and isinstance(entry[1], str)
            and isinstance(entry[3], str)):
        raise BadReply("bad alias")

    def param(path, name):
        obj: Any = bundle
        try:
            for key in path:
                obj = obj[key]
            if not isinstance(obj, torch.nn.Module):
                return None
            return obj.get_parameter(name)
        except (KeyError, IndexError, TypeError, AttributeError):
            return None

    a, b = param(entry[0], entry[1]), param(entry[2], entry[3])
    if a is not None and b is not None and a.shape == b.shape and a is not b:
        a.data = b.data


def _apply_writeback(bundle: dict, entry, link: Link) -> None:
    """Write one argument's in-place change (see :func:`rl101._remote._writeback`) back."""
    if not isinstance(entry, dict) or not isinstance(entry.get("path"), list):
        raise BadReply("bad write-back")
    obj: Any = bundle
    try:
        for key in entry["path"]:
            obj = obj[key]
    except (KeyError, IndexError, TypeError):
        raise BadReply("write-back to an unknown argument") from None
    kind = entry.get("kind")
    value = decode(entry.get("v"), None)
    torch = _torch_if_loaded()
    if kind == "array" and isinstance(obj, np.ndarray) and isinstance(value, np.ndarray):
        if obj.flags.writeable and value.shape == obj.shape:
            np.copyto(obj, value, casting="unsafe")
    elif kind == "rng" and isinstance(obj, np.random.Generator) and isinstance(value, dict):
        with contextlib.suppress(TypeError, ValueError, KeyError):
            obj.bit_generator.state = value
    elif kind == "list" and isinstance(obj, list) and isinstance(value, list):
        obj[:] = value
    elif kind == "dict" and isinstance(obj, dict) and isinstance(value, dict):
        obj.clear()
        obj.update(value)
    elif torch is not None and kind == "tensor" and isinstance(obj, torch.Tensor):
        new, grad = value.get("value"), value.get("grad")
        with torch.no_grad():
            if isinstance(new, torch.Tensor) and new.shape == obj.shape:
                obj.copy_(new)
        if isinstance(grad, torch.Tensor) and grad.shape == obj.shape and obj.requires_grad:
            obj.grad = grad.to(obj.dtype)
    elif torch is not None and kind == "module" and isinstance(obj, torch.nn.Module):
        state, grads = value.get("state"), value.get("grads") or {}
        with torch.no_grad(), contextlib.suppress(RuntimeError, TypeError, KeyError):
            obj.load_state_dict(state)
        params = dict(obj.named_parameters())
        for name, g in grads.items():
            p = params.get(name)
            if p is not None and isinstance(g, torch.Tensor) and g.shape == p.shape:
                p.grad = g.to(p.dtype)
    elif torch is not None and kind == "optimizer" and isinstance(obj, torch.optim.Optimizer):
        with contextlib.suppress(RuntimeError, TypeError, KeyError, ValueError):
            obj.load_state_dict(value)
    elif torch is not None and kind == "torch_rng" and isinstance(obj, torch.Generator):
        if isinstance(value, torch.Tensor) and value.dtype == torch.uint8:
            with contextlib.suppress(RuntimeError):
                obj.set_state(value)


class Remote:
    """An object that lives in the student's kernel; every use is a request answered with data.

    Attribute access, ``len``, indexing, iteration, truth value and ``numpy.asarray`` work; the
    results are data or further handles. Passed as an argument to another student function, a
    handle stands for the kernel object itself.
    """

    _rl101_remote = True  # rl101.grading.call: a proxy, no in-process guard to set up

    def __init__(self, link: Link, hid: int, type_name: str):
        object.__setattr__(self, "_rl101_link", link)
        object.__setattr__(self, "_rl101_id", hid)
        object.__setattr__(self, "_rl101_type", type_name)
        object.__setattr__(self, "_rl101_methods", {})

    def __getattr__(self, name: str):
        if name.startswith("__") and name.endswith("__"):
            raise AttributeError(name)
        cache = object.__getattribute__(self, "_rl101_methods")
        if name in cache:
            return cache[name]
        link = object.__getattribute__(self, "_rl101_link")
        value = link.value("getattr", id=object.__getattribute__(self, "_rl101_id"), name=name)
        if isinstance(value, RemoteCallable):
            cache[name] = value
        return value

    def __setattr__(self, name, value):
        raise AttributeError(f"cannot set {name!r} on an object of the student's kernel")

    def _op(self, op: str, **fields):
        link = object.__getattribute__(self, "_rl101_link")
        return link.value(op, id=object.__getattribute__(self, "_rl101_id"), **fields)

    def __len__(self):
        n = self._op("len")
        if type(n) is not int or n < 0:
            raise TypeError("len() of a student object gave no count")
        return n

    def __getitem__(self, key):
        return self._op("getitem", key=key)

    def __iter__(self):
        it = self._op("iter")
        if not isinstance(it, Remote):
            raise TypeError("iter() of a student object gave no iterator")
        return _RemoteIterator(it)

    def __next__(self):
        link = object.__getattribute__(self, "_rl101_link")
        payload = link.request("next", id=object.__getattribute__(self, "_rl101_id"))
        if payload.get("stop") is True:
            raise StopIteration
        return decode(payload.get("ok"), link)

    def __contains__(self, item):
        return self._op("contains", item=item) is True

    def __bool__(self):
        return self._op("bool") is True

    def __array__(self, dtype=None, copy=None):
        arr = self._op("array")
        if not isinstance(arr, np.ndarray):
            raise TypeError("the student's object is not an array")
        return arr if dtype is None else arr.astype(dtype)

    def __repr__(self):
        return f"<{object.__getattribute__(self, '_rl101_type')} in the student's kernel>"

    def __reduce__(self):
        return _remote._handle, (object.__getattribute__(self, "_rl101_id"),)


class _RemoteIterator:
    def __init__(self, handle: Remote):
        self.handle = handle

    def __iter__(self):
        return self

    def __next__(self):
        return self.handle.__next__()


class RemoteCallable(Remote):
    """A student's function, class or method: calling it is one request."""

    def __init__(self, link: Link, hid: int, type_name: str, name: str = ""):
        super().__init__(link, hid, type_name)
        object.__setattr__(self, "__name__", name if name.isidentifier() else "the function")

    def __call__(self, *args, **kwargs):
        link = object.__getattribute__(self, "_rl101_link")
        return link.call(object.__getattribute__(self, "_rl101_id"), args, kwargs)

    def _rl101_repeat(self, n, args, kwargs):
        link = object.__getattribute__(self, "_rl101_link")
        return link.repeat(object.__getattribute__(self, "_rl101_id"), n, args, kwargs)

    def __repr__(self):
        return f"<{object.__getattribute__(self, '__name__')} in the student's kernel>"


# -------------------------------------------------------------------------------------------
# running test cells here
# -------------------------------------------------------------------------------------------
def loaded_names(source: str) -> set[str]:
    """The names a cell reads (in its body, its functions, lambdas and comprehensions) and
    never binds itself: those a test cell may expect from the student's cells."""
    tree = ast.parse(source)
    loads, stores = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            (loads if isinstance(node.ctx, ast.Load) else stores).add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            stores.add(node.name)
        elif isinstance(node, ast.arg):
            stores.add(node.arg)
        elif isinstance(node, ast.alias):
            stores.add((node.asname or node.name).split(".")[0])
    return loads - stores


class TrustedCells:
    """The test cells' namespace: set-up cells run here too; names it lacks come from the
    kernel through ``link`` (fresh for every test cell, so a rebinding in a later solution
    cell is seen)."""

    def __init__(self, link: Link, *, name: str = "__rl101_tests__"):
        from rl101 import grading

        grading._TRUSTED_PROCESS[0] = True  # this process runs no student code
        self.link = link
        self.ns: dict[str, Any] = {"__name__": name, "__builtins__": builtins}
        self.from_kernel: dict[str, Any] = {}
        # every name a test cell has looked up in the kernel so far: functions defined by an
        # earlier test cell may use them at any later time, so each cell fetches them afresh
        self.kernel_names: set[str] = set()

    def _bind_kernel_names(self, source: str) -> None:
        for name, value in self.from_kernel.items():
            if self.ns.get(name) is value:
                del self.ns[name]
        self.from_kernel = {}
        self.kernel_names |= {n for n in loaded_names(source)
                              if n not in self.ns and not hasattr(builtins, n)}
        wanted = sorted(n for n in self.kernel_names if n not in self.ns)
        if wanted:
            self.from_kernel = self.link.resolve(wanted)
            self.ns.update(self.from_kernel)

    def run(self, source: str, *, label: str, timeout: float | None,
            from_kernel: bool = True) -> tuple[str, BaseException | None]:
        """Run a cell here; returns (what it printed, the exception it raised or None)."""
        out = io.StringIO()
        self.link.budget = timeout
        try:
            code = compile(source, f"<{label}>", "exec")
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
                if from_kernel:
                    self._bind_kernel_names(source)
                exec(code, self.ns)  # noqa: S102 - the instructor's test code
        except (KernelDied, KeyboardInterrupt):
            raise
        except BaseException as exc:  # noqa: BLE001 - a failed test, whatever it raised
            self.link.budget = None
            self.link.close()
            return out.getvalue(), exc
        self.link.budget = None
        self.link.close()
        return out.getvalue(), None
