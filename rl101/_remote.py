"""The student side of the grader's data-only boundary (runs in the sandboxed kernel).

When a notebook is graded, its test cells do not run in the student's kernel: they run in a
trusted process (:mod:`rl101.instructor.trusted`), and the student's functions are called
through proxies. Each call reaches this module as one request, evaluated by the kernel::

    __import__("rl101._remote", fromlist=["serve"]).serve("<base64 pickle of the request>")

and answered with **data only**: the reply is a JSON document (a mime bundle of type
:data:`MIME`) that the trusted side decodes with an explicit decoder; nothing the kernel sends
is ever unpickled. The request itself is a pickle made by the trusted side (the arguments: arrays,
environments, generators, networks), which is safe to load here: it comes from the grader.

Everything in this module runs in the student's interpreter, so a student can replace any of
it. That gains nothing: whatever this side answers is treated as the student's answer, and no
expected value, reference result or hidden test is ever sent here. The encoding rules are:

* ``None``, ``bool``, ``int``, ``float``, ``str`` (and their subclasses, reduced to the plain
  type), ``list``, ``tuple``, ``dict``, ``set``, named tuples whose class adds no methods:
  tagged JSON;
* numpy arrays and scalars of numeric, boolean or string dtype: raw bytes (base64) with dtype
  and shape; torch tensors: the same, plus ``requires_grad`` and, for a tensor with a graph,
  its Jacobian with respect to the tensors and network parameters that were passed in (so that
  ``loss.backward()`` on the trusted side gives the gradients the student's graph gives);
* anything else (a replay buffer, a trained agent, a network the student built, a generator)
  stays here, in a table of handles; the trusted side gets a handle and calls methods on it,
  which are again requests answered with data;
* an exception becomes its type name and message.

After a call, arguments the student's code changed in place (arrays, tensors and their
gradients, networks, random generators, lists and dicts) are sent back as data too, so the test
can see what the student did to them ("do not modify the argument", an optimiser step).
"""

from __future__ import annotations

import base64
import hashlib
import json
import pickle
import sys
from typing import Any

#: the mime type of every reply
MIME = "application/x-rl101-rpc+json"
#: tensors with more elements than this get no Jacobian (one backward pass per element)
MAX_JACOBIAN_OUTPUTS = 256
#: nesting depth beyond which a value is kept as a handle
MAX_DEPTH = 40

_handles: dict[int, Any] = {}
_next_id = [1]


class _Reply:
    """What ``serve`` returns: IPython formats it as one mime bundle (data, no repr)."""

    def __init__(self, payload: dict):
        self.payload = payload

    def _repr_mimebundle_(self, include=None, exclude=None):
        return {MIME: self.payload, "text/plain": "<rl101 reply>"}, {}


def _handle(hid: int):
    """The kernel object a trusted-side handle stands for (used when a handle is an argument)."""
    try:
        return _handles[hid]
    except KeyError:
        raise LookupError(f"no kernel object with handle {hid}") from None


def _new_handle(obj) -> int:
    hid = _next_id[0]
    _next_id[0] += 1
    _handles[hid] = obj
    return hid


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _torch():
    return sys.modules.get("torch")


def _is_namedtuple_class(cls) -> bool:
    return issubclass(cls, tuple) and hasattr(cls, "_fields")


def _plain_namedtuple(cls) -> bool:
    """A named tuple whose class adds no public method or property (a record of data)."""
    for klass in cls.__mro__:
        if klass in (tuple, object):
            continue
        for name, value in vars(klass).items():
            if name.startswith("_") or name in klass.__dict__.get("_fields", ()):
                continue
            if callable(value) or isinstance(value, (property, staticmethod, classmethod)):
                return False
    return True


class _NotData(Exception):
    pass


class _Encoder:
    def __init__(self, leaves=(), *, data_only: bool = False):
        self.leaves = list(leaves)  # the tensors a Jacobian is taken against
        self.data_only = data_only  # raise _NotData instead of making a handle

    def handle(self, obj) -> dict:
        if self.data_only:
            raise _NotData(type(obj).__name__)
        cls = type(obj)
        return {"$": "handle", "id": _new_handle(obj), "callable": callable(obj),
                "type": f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', '?')}",
                "name": str(getattr(obj, "__name__", ""))[:200] if callable(obj) else ""}

    def encode(self, obj, depth: int = 0):
        if depth > MAX_DEPTH:
            return self.handle(obj)
        if obj is None or obj is True or obj is False:
            return obj
        if isinstance(obj, bool):
            return bool(obj)
        if isinstance(obj, int):
            v = int(obj)
            return v if abs(v) < 2**53 else {"$": "int", "v": str(v)}
        if isinstance(obj, float):
            v = float(obj)
            return v if v == v and v not in (float("inf"), float("-inf")) else {
                "$": "float", "v": repr(v)}
        if isinstance(obj, complex):
            return {"$": "complex", "re": repr(obj.real), "im": repr(obj.imag)}
        if isinstance(obj, str):
            return str(obj)
        if isinstance(obj, (bytes, bytearray)):
            return {"$": "bytes", "b64": _b64(bytes(obj))}
        np = sys.modules.get("numpy")
        if np is not None:
            if isinstance(obj, np.ndarray):
                return self.array(np.asarray(obj), depth)
            if isinstance(obj, np.generic):
                return self.scalar(obj, np)
        torch = _torch()
        if torch is not None and isinstance(obj, torch.Tensor):
            return self.tensor(obj, torch)
        if isinstance(obj, tuple):
            cls = type(obj)
            items = [self.encode(v, depth + 1) for v in obj]
            if _is_namedtuple_class(cls):
                if not _plain_namedtuple(cls):
                    return self.handle(obj)
                return {"$": "ntuple", "name": str(cls.__name__),
                        "fields": [str(f) for f in cls._fields], "v": items}
            return {"$": "tuple", "v": items}
        if isinstance(obj, list):
            return {"$": "list", "v": [self.encode(v, depth + 1) for v in obj]}
        if isinstance(obj, dict):
            return {"$": "dict", "k": [self.encode(k, depth + 1) for k in obj],
                    "v": [self.encode(v, depth + 1) for v in obj.values()]}
        if isinstance(obj, (set, frozenset)):
            return {"$": "frozenset" if isinstance(obj, frozenset) else "set",
                    "v": [self.encode(v, depth + 1) for v in obj]}
        if isinstance(obj, range):
            return {"$": "range", "v": [obj.start, obj.stop, obj.step]}
        return self.handle(obj)

    def array(self, arr, depth):
        if arr.dtype.kind in "biufc":
            arr = arr.astype(arr.dtype.newbyteorder("<")) if arr.dtype.byteorder == ">" else arr
            return {"$": "nd", "dtype": arr.dtype.str, "shape": list(arr.shape),
                    "b64": _b64(arr.tobytes(order="C"))}
        if arr.dtype.kind == "U":
            return {"$": "ndstr", "shape": list(arr.shape), "v": [str(s) for s in arr.ravel()]}
        if arr.dtype.kind == "O":
            return {"$": "ndobj", "shape": list(arr.shape),
                    "v": [self.encode(v, depth + 1) for v in arr.ravel()]}
        return self.handle(arr)

    def scalar(self, x, np):
        arr = np.asarray(x)
        if arr.dtype.kind not in "biufc":
            return self.encode(x.item())
        return {"$": "npscalar", "dtype": arr.dtype.str, "b64": _b64(arr.tobytes())}

    def tensor(self, t, torch):
        with torch._C.DisableTorchFunctionSubclass():
            plain = t.detach().cpu()
            if plain.dtype in (torch.bfloat16, torch.float16):
                plain = plain.float()
            arr = plain.contiguous().numpy() if plain.dtype != torch.bool else (
                plain.numpy().copy())
            out = {"$": "tensor", "dtype": str(t.dtype).removeprefix("torch."),
                   "shape": list(arr.shape), "npdtype": arr.dtype.str,
                   "b64": _b64(arr.tobytes()), "rg": bool(t.requires_grad)}
            if t.requires_grad and t.grad_fn is not None and self.leaves:
                jac = self.jacobian(t, torch)
                if jac:
                    out["jac"] = jac
        return out

    def jacobian(self, t, torch):
        """d t / d leaf for every leaf the graph reaches: [{"leaf": i, nd}]."""
        n = t.numel()
        if n == 0 or n > MAX_JACOBIAN_OUTPUTS:
            return None
        leaves = [leaf for leaf in self.leaves]
        flat = t.reshape(-1)
        rows: list[list] = [[] for _ in leaves]
        try:
            for k in range(n):
                grads = torch.autograd.grad(flat[k], leaves, retain_graph=True,
                                            allow_unused=True)
                for i, g in enumerate(grads):
                    rows[i].append(None if g is None else g.detach().double().cpu())
        except RuntimeError:
            return None  # a graph already freed (the student called backward), an int tensor
        out = []
        for i, leaf in enumerate(leaves):
            if all(g is None for g in rows[i]):
                continue
            full = torch.stack([torch.zeros(leaf.shape, dtype=torch.float64) if g is None else g
                                for g in rows[i]]).reshape(*t.shape, *leaf.shape)
            out.append({"leaf": i, **self.array(full.numpy(), 0)})
        return out or None


# -- the arguments: what is walked for gradients and written back --------------------------
def walk(obj, path=(), depth=0):
    """(path, object) for the arguments and their items, two levels into the arguments'
    lists, tuples and dicts: where tensors, networks, arrays and generators are looked for.
    The trusted side walks the arguments it sends the same way, so the paths agree."""
    yield path, obj
    if depth >= 3:
        return
    if isinstance(obj, (list, tuple)) and len(obj) <= 64:
        for i, v in enumerate(obj):
            yield from walk(v, (*path, i), depth + 1)
    elif isinstance(obj, dict) and len(obj) <= 64 and all(isinstance(k, str) for k in obj):
        for k, v in obj.items():
            yield from walk(v, (*path, k), depth + 1)


def grad_leaves(args: dict):
    """The tensors the student's result may be differentiated against, in a fixed order:
    tensors that require a gradient, and the parameters of networks, among the arguments."""
    torch = _torch()
    if torch is None:
        return []
    leaves = []
    for _path, obj in walk(args):
        if isinstance(obj, torch.Tensor) and obj.requires_grad:
            leaves.append(obj)
        elif isinstance(obj, torch.nn.Module):
            leaves += [p for _n, p in obj.named_parameters() if p.requires_grad]
    return leaves


def _digest(obj) -> str | None:
    np = sys.modules.get("numpy")
    torch = _torch()
    h = hashlib.blake2b(digest_size=16)
    if np is not None and isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biufc":
            return None
        h.update(repr((obj.dtype.str, obj.shape)).encode())
        h.update(np.ascontiguousarray(obj).tobytes())
        return h.hexdigest()
    if torch is not None and isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(t.numpy().tobytes() if t.dtype not in (torch.bfloat16, torch.float16)
                 else t.float().numpy().tobytes())
        if obj.grad is not None:
            h.update(obj.grad.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()
    if torch is not None and isinstance(obj, torch.nn.Module):
        for name, t in obj.state_dict().items():
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
        for p in obj.parameters():
            if p.grad is not None:
                h.update(p.grad.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()
    if torch is not None and isinstance(obj, torch.optim.Optimizer):
        h.update(repr(_Encoder().encode(obj.state_dict())).encode())
        return h.hexdigest()
    if isinstance(obj, (list, dict)):
        try:
            text = json.dumps(_Encoder(data_only=True).encode(obj), sort_keys=True)
        except (TypeError, ValueError, _NotData):
            return None  # holds something that is not data: not sent back
        return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()
    return None


def _state(obj):
    """What is sent back for an argument changed in place, as (kind, data)."""
    np = sys.modules.get("numpy")
    torch = _torch()
    if np is not None and isinstance(obj, np.ndarray):
        return "array", obj
    if np is not None and isinstance(obj, np.random.Generator):
        return "rng", obj.bit_generator.state
    if torch is not None:
        if isinstance(obj, torch.Tensor):
            return "tensor", {"value": obj.detach(), "grad": None if obj.grad is None
                              else obj.grad.detach()}
        if isinstance(obj, torch.nn.Module):
            return "module", {"state": dict(obj.state_dict()),
                              "grads": {n: p.grad.detach() for n, p in obj.named_parameters()
                                        if p.grad is not None}}
        if isinstance(obj, torch.optim.Optimizer):
            return "optimizer", obj.state_dict()
        if isinstance(obj, torch.Generator):
            return "torch_rng", obj.get_state()
    if isinstance(obj, (list, dict)):
        return ("list" if isinstance(obj, list) else "dict"), obj
    return None


def _tracked(args: dict):
    """The arguments whose in-place changes are sent back: path -> digest before the call."""
    np = sys.modules.get("numpy")
    torch = _torch()
    out = {}
    for path, obj in walk(args):
        if len(path) < 2:  # the argument list and keyword dict themselves
            continue
        if np is not None and isinstance(obj, np.random.Generator):
            out[path] = "always"
        elif torch is not None and isinstance(obj, torch.Generator):
            out[path] = "always"
        else:
            d = _digest(obj)
            if d is not None:
                out[path] = d
    return out


def _at(args, path):
    obj = args
    for key in path:
        obj = obj[key]
    return obj


def aliases(args: dict) -> list:
    """Parameters of the argument networks that share their storage after the call, as
    [[path, name, path of the first, name of the first], ...]: a target network whose tensors
    are the online network's (``p_target.data = p``) is sent back as such."""
    torch = _torch()
    if torch is None:
        return []
    first: dict = {}
    out = []
    for path, obj in walk(args):
        if not isinstance(obj, torch.nn.Module) or len(path) < 2:
            continue
        for name, p in obj.named_parameters(remove_duplicate=False):
            key = (p.untyped_storage().data_ptr(), p.storage_offset(), tuple(p.shape))
            if key in first and first[key][0] != list(path):
                out.append([list(path), name, *first[key]])
            else:
                first.setdefault(key, (list(path), name))
    return out


def _writeback(args: dict, before: dict) -> list:
    enc = _Encoder(data_only=True)
    out = []
    for path, digest in before.items():
        try:
            obj = _at(args, path)
        except (KeyError, IndexError, TypeError):
            continue
        if digest != "always" and _digest(obj) == digest:
            continue
        state = _state(obj)
        if state is not None:
            try:
                out.append({"path": list(path), "kind": state[0], "v": enc.encode(state[1])})
            except _NotData:
                continue
    return out


# -- the server ------------------------------------------------------------------------------
def _error(exc: BaseException) -> dict:
    cls = type(exc)
    try:
        message = str(exc)
    except Exception:  # noqa: BLE001 - a student's exception whose __str__ fails
        message = "<no message>"
    return {"raise": {"type": f"{getattr(cls, '__module__', '')}.{cls.__qualname__}",
                      "name": cls.__name__, "msg": message[:4000]}}


def _lookup(name: str):
    ip = sys.modules.get("IPython")
    shell = ip.get_ipython() if ip is not None else None
    ns = shell.user_ns if shell is not None else vars(sys.modules["__main__"])
    if name not in ns:
        return False, None
    return True, ns[name]


def _run(request: dict) -> dict:
    op = request["op"]
    if op == "resolve":
        enc = _Encoder()
        found = {}
        for name in request["names"]:
            present, value = _lookup(name)
            if present:
                found[name] = enc.encode(value)
        return {"ok": {"$": "dict", "k": list(found), "v": list(found.values())}}
    if op == "release":
        for hid in request["ids"]:
            _handles.pop(hid, None)
        return {"ok": None}
    target = _handle(request["id"])
    if op == "repeat":  # n calls in a row with the same (unpickled once) arguments
        args = {"args": list(request.get("args", ())), "kwargs": dict(request.get("kwargs", {}))}
        before = _tracked(args)
        results = [target(*args["args"], **args["kwargs"]) for _ in range(int(request["n"]))]
        return {"ok": _Encoder().encode(results), "writeback": _writeback(args, before)}
    if op in ("call", "method"):
        args = {"args": list(request.get("args", ())), "kwargs": dict(request.get("kwargs", {}))}
        np = sys.modules.get("numpy")
        for path in request.get("readonly", ()):
            obj = _at(args, tuple(path))
            if np is not None and isinstance(obj, np.ndarray):
                obj.flags.writeable = False
        before = _tracked(args)
        fn = getattr(target, request["name"]) if op == "method" else target
        result = fn(*args["args"], **args["kwargs"])
        encoded = _Encoder(grad_leaves(args)).encode(result)
        return {"ok": encoded, "writeback": _writeback(args, before), "aliases": aliases(args)}
    enc = _Encoder()
    if op == "getattr":
        return {"ok": enc.encode(getattr(target, request["name"]))}
    if op == "len":
        return {"ok": len(target)}
    if op == "getitem":
        return {"ok": enc.encode(target[request["key"]])}
    if op == "iter":
        return {"ok": enc.handle(iter(target))}
    if op == "next":
        try:
            return {"ok": enc.encode(next(target))}
        except StopIteration:
            return {"stop": True}
    if op == "bool":
        return {"ok": bool(target)}
    if op == "contains":
        return {"ok": bool(request["item"] in target)}
    if op == "array":
        np = sys.modules["numpy"]
        return {"ok": enc.encode(np.asarray(target))}
    raise ValueError(f"unknown request {op!r}")


def _answer(raw: bytes) -> dict:
    try:
        request = pickle.loads(raw)
        payload = _run(request)
    except BaseException as exc:  # noqa: BLE001 - everything the student's code raises
        payload = _error(exc)
    try:
        json.dumps(payload, allow_nan=False)
    except (TypeError, ValueError) as exc:
        payload = {"raise": {"type": "builtins.TypeError", "name": "TypeError",
                             "msg": f"the result could not be sent to the grader: {exc}"}}
    return payload


def serve(blob: str) -> _Reply:
    """Answer one request of the trusted side, sent as a user expression (the slow path)."""
    return _Reply(_answer(base64.b64decode(blob)))


_SERVERS: dict[str, Any] = {}


def _recv_exactly(conn, n: int) -> bytes | None:
    chunks, got = [], 0
    while got < n:
        chunk = conn.recv(min(n - got, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def serve_socket(paths: list[str], accept_timeout: float = 60.0) -> _Reply:
    """Answer the requests of one test cell over a Unix socket (the fast path), in the
    kernel's main thread, until the trusted side sends ``end`` or hangs up.

    The socket is the first of ``paths`` whose directory exists: in the sandbox, the
    launcher's relay (:func:`rl101.instructor.sandbox.rpc_socket_path`) connects to it. A frame
    is a 4-byte big-endian length and that many bytes: a pickled request, then a JSON reply.
    An interrupt (the cell's time limit) while a request runs becomes that request's error.
    """
    import os
    import socket
    import struct

    path = next((p for p in paths if os.path.isdir(os.path.dirname(p))), None)
    if path is None:
        raise FileNotFoundError("no directory for the grader's socket")
    server = _SERVERS.get(path)
    if server is None:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(path)
        server.listen(1)
        _SERVERS[path] = server
    server.settimeout(accept_timeout)
    conn, _ = server.accept()
    conn.settimeout(None)
    try:
        while True:
            try:
                head = _recv_exactly(conn, 4)
                if head is None:
                    break
                raw = _recv_exactly(conn, struct.unpack(">I", head)[0])
            except KeyboardInterrupt:  # an interrupt that came after its request was answered
                continue
            if raw is None or raw == b"end":
                break
            reply = json.dumps(_answer(raw), allow_nan=False).encode()
            conn.sendall(struct.pack(">I", len(reply)) + reply)
    finally:
        conn.close()
    return _Reply({"ok": None})
