r"""Run the auto-grader's kernels inside a bubblewrap sandbox.

nbgrader executes a student's notebook with the instructor's permissions: without a sandbox the
student's code can read ``course/source`` (solutions, hidden tests), the gradebook, every other
student's submission, the instructor's home directory and the network, and whatever a cell
prints reaches the student's feedback. This module gives the grader a Jupyter kernel that runs
inside `bubblewrap <https://github.com/containers/bubblewrap>`_ (Debian/Ubuntu package
``bubblewrap``) instead:

* **default-deny file system**: the kernel starts from an empty root and sees only what is
  mounted into it, all of it **read-only**:

  - programs and shared libraries, the dynamic loader's cache and configuration, time zones,
    fonts and their configuration, the CPU topology (:data:`SYSTEM_PATHS`);
  - the Python installation: ``sys.base_prefix`` (the interpreter and its standard library),
    ``sys.prefix`` (the virtual environment) and the site-packages directories on ``sys.path``;
  - the ``rl101`` package directory itself, at the path the import system finds it at. With an
    editable install (``pip install -e .``) that is ``<checkout>/rl101``, where setuptools'
    finder in site-packages maps ``rl101``: only that directory is mounted, not the checkout
    around it (``course/source``, ``.git``); its ``instructor`` subpackage is hidden;
  - the kernel's working directory: the one submission being graded, except its notebooks
    (during ``nbgrader autograde`` the notebook being run already holds the hidden tests);

  plus a private, size-limited ``/tmp`` (``HOME`` is :data:`SCRATCH_HOME` in it: IPython,
  matplotlib, torch and XDG caches write there), a minimal ``/dev`` and the sandbox's own
  ``/proc``. Nothing else of the host exists inside: not the rest of the course (source,
  release, other students, the gradebook), not other courses, not the repository, not ``/etc``
  (``passwd``, ``shadow``, ``ssl``), not the home directories or ``/root``, not ``/run`` (host
  services' sockets), ``/srv``, ``/mnt``, ``/var``. Paths the policy *hides* (by default the
  course root and its repository, the home directories, the Jupyter runtime directory, with its
  connection files) are covered by an empty tmpfs wherever they lie inside something mounted,
  so a Python installation that contains a course shows nothing of it;
* **no network**: a fresh network namespace with only its own loopback (the kernel talks to the
  grader through Unix sockets that :func:`launch` relays to the ports the grader expects, so no
  client configuration is needed);
* **no privileges**: all capabilities dropped (bubblewrap keeps them for root unless told), no
  nested user namespaces, own PID namespace (every process the student starts dies with the
  kernel), own IPC and UTS namespaces, a cleaned environment (no tokens in ``os.environ``);
* **no tells**: nothing in the kernel's environment says that it is being graded: no
  ``RL101_*`` variable at all (not even the instructor's ``RL101_REVEAL_ANSWERS``: the trusted
  grader reads that itself), the host's own host name (the UTS namespace starts as a copy),
  ``HOME``, ``USER`` and ``LOGNAME`` set as in an ordinary session;
* **resource limits**: memory (``memory_mb`` of data per process: a memory bomb gets
  ``MemoryError``; the address space gets 2 GiB more for shared libraries: an idle kernel that
  imported torch and trained a small network maps about 1.5 GiB, 0.4 GiB of it data), CPU
  time (``cpu_seconds`` per process; the kernel is killed when it runs out), wall-clock time
  (``wall_seconds`` for the kernel's whole life, default an hour: the launcher kills the
  sandbox then, so a kernel that sleeps, which never reaches its CPU limit, still ends; the
  per-cell limit is nbgrader's ``Execute.timeout``), file size, no core dumps, and the number
  of processes *and threads* of the whole submission (``max_procs``, default 256: a fork bomb
  gets ``BlockingIOError`` / ``EAGAIN`` and the kernel and grader go on). The process cap is a
  per-kernel cgroup (``pids.max``; with cgroup v2, also ``memory.max`` and ``cpu.max`` where
  those controllers are delegated), made by the launcher next to its own cgroup and removed
  when the kernel ends (a launcher killed outright, as ``shutdown_kernel(now=True)`` does,
  leaves an empty group, which the next launcher removes): cgroup v2 where the ``pids``
  controller is enabled for the launcher's cgroup's children, else the cgroup v1 ``pids``
  hierarchy. Without a writable cgroup it falls back to ``RLIMIT_NPROC``, set *inside* the
  sandbox (so it counts the sandbox's own user namespace only, not every process of the
  grader's user), which binds only when the grader is not root: the kernel runs as the
  grader's uid, and Linux exempts uid 0 (mapped to root by bubblewrap's user namespace,
  ``--uid`` included) from ``RLIMIT_NPROC``. A root grader
  without a writable cgroup has no process cap, and says so on stderr (``check`` too).
  Measured on the development machine (Linux 6.18, root in a container, cgroup v1 with a
  cgroup v2 ``unified`` mount that has no controllers): the v1 ``pids`` hierarchy works and is
  used; ``RLIMIT_NPROC`` does not bind root, inside or outside the user namespace, with or
  without ``--uid``; it binds a grader that runs as another uid (a setuid drop before
  ``bwrap`` works too, but the kernel could then no longer read submissions and environments
  that only root may read, and its count would be shared by every kernel of that uid, so the
  launcher does not drop privileges).

Teardown: a sandboxed kernel never outlives its grader. jupyter_client starts the launcher in
a session of its own, so the launcher watches the grader (``JPY_PARENT_PID``) and kills the
sandbox as soon as the grader is gone (SIGKILL, the OOM killer, a closed terminal: SIGHUP
kills the grader, and the launcher too if it gets one), *then* says so on stderr: that stderr
is often a pipe whose reader died with the grader, or a closed terminal, and no failed write
(``EPIPE``, ``EIO``; SIGPIPE is ignored) stops the teardown. bwrap runs with
``--die-with-parent``, so a launcher killed outright takes the sandbox with it, and the
sandbox's PID namespace takes every process the student started. Measured (tests, loaded
2-core machine): the kernel and its children are gone 0.2 to 0.6 s after the grader's
SIGKILL, with the grader's output on a pipe nobody reads, on a file or on a closed terminal,
and 0.01 s after the launcher's own SIGKILL.

The kernel is an ordinary Jupyter kernelspec whose ``argv`` is
``[python, "-m", "rl101.instructor.sandbox", "launch", <policy options>, "--",
"{connection_file}"]``, so ``nbgrader autograde``, ``nbgrader validate`` and the formgrader all
use it once ``course/nbgrader_config.py`` names it::

    from rl101.instructor import sandbox
    c.Execute.kernel_name = sandbox.ensure_kernelspec(course_root=ROOT)

``Execute.kernel_name`` set in the configuration wins over the notebook's
``metadata.kernelspec`` (nbclient reads the metadata only when no kernel name is configured), so a
student cannot pick another kernel by editing the notebook's metadata.

If ``bwrap`` is missing or does not work, the launcher refuses to start the kernel (the grader
then reports a dead kernel): it never falls back to running unsandboxed on its own. For
development on a machine without bubblewrap, ``RL101_UNSAFE_NO_SANDBOX=1`` runs the kernel
directly (with the resource limits, without any isolation) and says so on stderr.

Command line::

    python -m rl101.instructor.sandbox check               # is bwrap installed and functional?
    python -m rl101.instructor.sandbox check --kernel NAME # ... and does that kernelspec run code?
    python -m rl101.instructor.sandbox mounts [--course-root course]  # what a kernel sees
    python -m rl101.instructor.sandbox install --course-root course [--memory-mb 2048] \
        [--cpu-seconds 600] [--wall-seconds 3600] [--max-procs 256]
    python -m rl101.instructor.sandbox launch [policy options] -- CONNECTION_FILE [kernel args]

Other packages installed in editable mode (a ``.pth`` file or finder pointing outside
site-packages) are not mounted: pass their directories as ``expose`` (``--expose``) if a kernel
needs them.

What the sandbox does not stop: code inside the kernel still sees what it is given (its own
submission, the files nbgrader copies next to it from ``source/<assignment>/``, the Python
installation, ``rl101``, the system's programs and libraries), can fork up to ``max_procs``
(without a writable cgroup, as root: without end; the memory and CPU limits are per process
unless cgroup v2 delegates ``memory`` and ``cpu``), can tell from its working directory
(``autograded/<student>/<assignment>``), its read-only file system and its missing network
that it is not on a student's laptop, and can manipulate its own kernel and outputs (IPython
hooks, ``sys.excepthook``, printing what the hidden tests send it): that is the business of
the grading code (``rl101.grading``, ``rl101.instructor.nbgrader_ext``), not of the sandbox.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hashlib
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

KERNEL_NAME = "rl101-sandbox"
UNSAFE_ENV = "RL101_UNSAFE_NO_SANDBOX"
KERNELSPEC_PREFIX_ENV = "RL101_KERNELSPEC_PREFIX"

# Inside the sandbox: the tmpfs that holds the kernel's connection file and sockets.
KERNEL_DIR = "/run/rl101-kernel"
# The name, in KERNEL_DIR, of the socket the kernel serves the test cells' data link on
# (rl101._remote.serve_socket); the launcher relays it to rpc_socket_path(connection file).
RPC_SOCKET = "rpc"


def rpc_socket_path(connection_file: str | os.PathLike) -> str:
    """The grader's end of a kernel's data link: a Unix socket next to its connection file
    (or in the temporary directory, where that path would be too long for a socket)."""
    path = os.path.abspath(os.fspath(connection_file)) + ".rpc"
    if len(path.encode()) > 100:
        digest = hashlib.sha256(path.encode()).hexdigest()[:16]
        path = os.path.join(tempfile.gettempdir(), f"rl101-rpc-{digest}.sock")
    return path
_CHANNELS = ("shell", "iopub", "stdin", "control", "hb")
# Address space allowed beyond memory_mb: shared libraries, thread stacks and malloc arenas.
_AS_HEADROOM_MB = 2048

# Host paths every sandbox shows read-only, where they exist (a symbolic link is recreated as
# the same link): programs (subprocesses, /bin/sh, pulp's solver helpers), shared libraries and
# the dynamic loader's cache and configuration, time zones, fonts and fontconfig (matplotlib),
# and the CPU topology that OpenBLAS and torch read. Nothing else of the host is there unless a
# policy exposes it. Not /etc/passwd (the kernel gets USER, LOGNAME and HOME in its
# environment), not /etc/ssl (no network), not /usr/share or /usr/local as a whole.
SYSTEM_PATHS = (
    "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32",
    "/usr/bin", "/usr/sbin", "/usr/lib", "/usr/lib32", "/usr/lib64", "/usr/libx32",
    "/usr/local/lib",
    "/usr/share/zoneinfo", "/usr/share/fonts", "/usr/share/fontconfig",
    "/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/localtime",
    "/etc/timezone", "/etc/alternatives", "/etc/fonts",
    "/sys/devices/system/cpu",
)
# The sandboxed kernel's HOME, in its private /tmp (writable, gone with the kernel).
SCRATCH_HOME = "/tmp/home"
# Environment variables passed through into the sandbox (everything else is dropped).
_ENV_KEEP = {"PATH", "LANG", "LANGUAGE", "TZ", "TERM", "USER", "LOGNAME", "VIRTUAL_ENV",
             "JPY_SESSION_NAME", "MPLBACKEND", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"}
_ENV_KEEP_PREFIXES = ("LC_", "PYTHON")
_ENV_DROP = {UNSAFE_ENV, "PYTHONSTARTUP", "PYTHONINSPECT", "JPY_PARENT_PID",
             "PYTHONPYCACHEPREFIX"}


class SandboxError(RuntimeError):
    """The sandbox cannot be set up (bwrap missing or broken, or an unsafe configuration)."""


# ---------------------------------------------------------------------------------------------
# Policy: what the sandbox shows, what it hides inside that, how much it may use
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Policy:
    """What a sandboxed kernel may see and use.

    ``expose``: host paths mounted read-only (in addition to :data:`SYSTEM_PATHS`); nothing
    else of the host is visible. ``hide``: host paths covered by an empty read-only tmpfs
    (directories) or made unreadable (files) where they lie inside an exposed path (elsewhere
    they are absent anyway). The more specific path wins; for the same path, hiding wins. The
    kernel's working directory is always mounted (read-only unless ``writable_cwd``) and must
    not itself be a hidden path. ``memory_mb``: data (heap) limit of each sandboxed process;
    ``cpu_seconds``: CPU-time limit of each sandboxed process (the kernel is killed when it
    runs out); ``wall_seconds``: wall-clock limit of the whole kernel (the launcher kills the
    sandbox then); ``max_procs``: processes and threads of the whole sandbox together (a
    per-kernel cgroup's ``pids.max``; without a writable cgroup ``RLIMIT_NPROC`` inside the
    sandbox, which does not bind root: see the module docstring); ``tmp_mb``: size of the
    private ``/tmp``; ``threads``: default BLAS / OpenMP thread count.
    """

    hide: tuple[str, ...] = ()
    expose: tuple[str, ...] = ()
    memory_mb: int = 2048
    cpu_seconds: int = 600
    tmp_mb: int = 256
    file_mb: int = 256
    threads: int = 1
    writable_cwd: bool = False
    #: a directory shown at the ``rl101`` package's path instead of the package (the launcher
    #: sets it to :func:`rl101.instructor.kernel_view.ensure_view`: the package without its
    #: reference implementations and instructor tooling)
    package_view: str = ""
    wall_seconds: int = 3600
    max_procs: int = 256

    def to_args(self) -> list[str]:
        args = ["--memory-mb", str(self.memory_mb), "--cpu-seconds", str(self.cpu_seconds),
                "--tmp-mb", str(self.tmp_mb), "--file-mb", str(self.file_mb),
                "--threads", str(self.threads), "--wall-seconds", str(self.wall_seconds),
                "--max-procs", str(self.max_procs)]
        for p in self.hide:
            args += ["--hide", p]
        for p in self.expose:
            args += ["--expose", p]
        if self.writable_cwd:
            args.append("--writable-cwd")
        return args


def _real(path: str | os.PathLike) -> str:
    return os.path.realpath(os.path.abspath(os.path.expanduser(os.fspath(path))))


def _abs(path: str | os.PathLike) -> str:
    return os.path.normpath(os.path.abspath(os.path.expanduser(os.fspath(path))))


def _is_within(path: str, parent: str) -> bool:
    """``path`` equals ``parent`` or lies below it (both real, absolute)."""
    return path == parent or parent == "/" or path.startswith(parent.rstrip("/") + "/")


def _git_toplevel(path: str) -> str | None:
    p = Path(path)
    for d in (p, *p.parents):
        if (d / ".git").exists():
            return str(d)
    return None


def default_hidden_paths(course_root: str | os.PathLike | None = None) -> list[str]:
    """Host paths a grading kernel must not see even where they lie inside an exposed one.

    The course root (source, release, submitted, autograded, feedback, the gradebook), the
    repository that contains it (its ``.git`` holds every committed solution), the nbgrader
    exchange, the home directories (credentials, the Jupyter server's files), ``/mnt`` and
    ``/media``, and the Jupyter runtime directory (other kernels' connection files and keys).
    With a default-deny sandbox these matter only where an exposed directory (a Python
    installation, say) contains them; the kernel's own submission is mounted back on top.
    """
    paths: list[str] = []
    if course_root is not None:
        root = _real(course_root)
        paths.append(root)
        top = _git_toplevel(root)
        if top is not None:
            paths += [top, os.path.join(top, ".git")]
    # the nbgrader exchange, and every home directory (credentials, the Jupyter server's files)
    paths += ["/srv/nbgrader", "/home", "/root", "/mnt", "/media"]
    home = os.path.expanduser("~")
    if home not in ("", "/", "~"):
        paths.append(home)
    try:
        from jupyter_core.paths import jupyter_runtime_dir

        paths.append(jupyter_runtime_dir())
    except ImportError:  # pragma: no cover - jupyter_core comes with every kernel
        pass
    return _dedupe(_real(p) for p in paths)


def package_dirs() -> list[str]:
    """The ``rl101`` package directory, as the import system finds it and as it really is.

    ``rl101.__path__`` is what an editable install's finder maps ``rl101`` to (the checkout's
    ``rl101/``, never the checkout itself); the kernel must find it at that very path.
    """
    import rl101

    return _dedupe([*(_abs(p) for p in rl101.__path__), *(_real(p) for p in rl101.__path__)])


def private_package_paths() -> list[str]:
    """Parts of the ``rl101`` package a grading kernel has no business with: the instructor
    tooling (this module, the grader, the integrity scan, the nbgrader preprocessors)."""
    return [os.path.join(d, "instructor") for d in package_dirs()]


def default_exposed_paths() -> list[str]:
    """Host paths a grading kernel needs (beyond :data:`SYSTEM_PATHS`), read-only.

    The interpreter and its installation (``sys.base_prefix``, ``sys.base_exec_prefix``: the
    standard library, ``lib-dynload``), the virtual environment (``sys.prefix``), the
    site-packages directories (``site.getsitepackages()``, the user site when it is enabled, the
    ``site-packages`` / ``dist-packages`` entries of ``sys.path``) and the ``rl101`` package
    directory (:func:`package_dirs`). Not the other ``sys.path`` entries: a script's directory,
    ``PYTHONPATH`` or an editable install's ``.pth`` entry can be anything (``/tmp``, the
    repository); pass those as ``expose`` if a kernel needs them.
    """
    import site
    import sysconfig

    paths = [sys.prefix, sys.exec_prefix, sys.base_prefix, sys.base_exec_prefix,
             os.path.dirname(_real(sys.executable))]
    paths += [sysconfig.get_path(name) for name in ("stdlib", "platstdlib", "purelib", "platlib")]
    paths += site.getsitepackages()
    if site.ENABLE_USER_SITE:
        paths.append(site.getusersitepackages())
    paths += [p for p in sys.path if p and os.path.isabs(p)
              and {"site-packages", "dist-packages"} & set(Path(p).parts)]
    found = [p for p in paths if p and os.path.exists(p)]
    return _dedupe([*(_real(p) for p in found), *package_dirs()])


def _dedupe(paths) -> list[str]:
    out: list[str] = []
    for p in paths:
        if p not in out:
            out.append(p)
    return out


# ---------------------------------------------------------------------------------------------
# bubblewrap
# ---------------------------------------------------------------------------------------------


@dataclass
class Bwrap:
    """An installed ``bwrap`` and what it supports here."""

    path: str
    version: str = ""
    userns: bool = False  # can create a user namespace (then nested ones can be disabled)
    disable_userns: bool = False
    size: bool = False  # --size for tmpfs (bubblewrap >= 0.7)
    problems: list[str] = field(default_factory=list)


def find_bwrap() -> Bwrap:
    """Locate ``bwrap`` and probe it; raise :class:`SandboxError` if it is missing or broken."""
    path = shutil.which("bwrap")
    if path is None:
        raise SandboxError(
            "bubblewrap (bwrap) is not installed, so student code cannot be sandboxed; install it "
            "(Debian/Ubuntu: apt-get install -y bubblewrap) or, for development only, set "
            f"{UNSAFE_ENV}=1 to run kernels without a sandbox"
        )
    bw = Bwrap(path=path)
    try:
        bw.version = subprocess.run([path, "--version"], capture_output=True, text=True,
                                    timeout=10).stdout.strip()
        helptext = subprocess.run([path, "--help"], capture_output=True, text=True,
                                  timeout=10).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise SandboxError(f"{path} does not run: {exc}") from exc
    bw.size = "--size" in helptext
    base = ["--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", "--unshare-pid",
            "--unshare-net", "--unshare-ipc", "--die-with-parent", "--cap-drop", "ALL"]
    if _probe(path, ["--unshare-user", *base]):
        bw.userns = True
        bw.disable_userns = ("--disable-userns" in helptext
                             and _probe(path, ["--unshare-user", "--disable-userns", *base]))
    elif err := _probe(path, base, want_error=True):
        raise SandboxError(
            f"{path} ({bw.version}) cannot create a sandbox here: {err.strip()}. In a container, "
            "bubblewrap needs unprivileged user namespaces or CAP_SYS_ADMIN (e.g. docker run "
            f"--security-opt seccomp=unconfined --cap-add SYS_ADMIN); {UNSAFE_ENV}=1 runs kernels "
            "without a sandbox (development only)"
        )
    if not bw.userns:
        bw.problems.append("no user namespace: nested namespaces cannot be disabled")
    if not bw.size:
        bw.problems.append("bwrap too old for --size: /tmp is not size-limited")
    return bw


def _probe(path: str, args: list[str], want_error: bool = False):
    try:
        proc = subprocess.run([path, *args, "true"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError) as exc:
        return str(exc) if want_error else False
    if want_error:
        return "" if proc.returncode == 0 else (proc.stderr or f"exit status {proc.returncode}")
    return proc.returncode == 0


def _rules(policy: Policy, cwd: str) -> dict[str, tuple[str, str]]:
    """Sandbox path -> (kind, host source); kind in {"ro", "rw", "link", "hide", "scratch"}."""
    rules: dict[str, tuple[str, str]] = {}
    for p in SYSTEM_PATHS:
        if os.path.islink(p):
            rules[p] = ("link", os.readlink(p))
        elif os.path.exists(p):
            rules[p] = ("ro", p)
    binds: list[tuple[str, str]] = []
    for p in policy.expose:
        src = _real(p)
        if src == "/":
            raise SandboxError("the sandbox policy exposes / (the whole file system)")
        for dest in _dedupe([src, _abs(p)]):
            rules[dest] = ("ro", src)
            binds.append((dest, src))
    for p in policy.hide:
        src = _real(p)
        if src == "/":
            continue
        rules[src] = ("hide", src)
        for dest, bsrc in binds:  # a path exposed under another name shows it there too
            if dest != bsrc and _is_within(src, bsrc):
                rules[dest + src[len(bsrc.rstrip("/")):]] = ("hide", src)
    if policy.package_view:
        # the kernel's own copy of rl101 at the package's path; what the policy hides inside
        # the real package (rl101/instructor) is not in the copy at all
        view = _real(policy.package_view)
        for d in package_dirs():
            for dest in [r for r in rules if _is_within(r, d) and r != d]:
                del rules[dest]
            rules[d] = ("ro", view)
    if rules.get(cwd, ("",))[0] == "hide":
        raise SandboxError(f"the kernel's working directory {cwd} is hidden by the sandbox policy")
    if cwd == "/tmp":
        raise SandboxError("the kernel's working directory cannot be /tmp (its private scratch)")
    rules["/tmp"] = ("scratch", "")
    rules[cwd] = ("rw" if policy.writable_cwd else "ro", cwd)
    # The notebooks next to the kernel are not for it to read: during `nbgrader autograde` the
    # one being run already holds the hidden tests (nbgrader's OverwriteCells wrote them back
    # before executing it), and what a cell reads it can print into the feedback.
    try:
        names = os.listdir(cwd)
    except OSError:
        names = []
    for name in names:
        path = os.path.join(cwd, name)
        if name.endswith(".ipynb") and os.path.isfile(path):
            rules[path] = ("hide", path)
    return rules


def _mount_plan(policy: Policy, cwd: str, bw: Bwrap) -> tuple[list[str], list[str]]:
    """bwrap file-system arguments (empty root, then what is shown) and the tmpfs mounts to
    make read-only once everything is in place."""
    tmp_size = ["--size", str(policy.tmp_mb * 2**20)] if bw.size else []
    shm_size = ["--size", str(min(policy.tmp_mb, 64) * 2**20)] if bw.size else []
    args = ["--dev", "/dev", "--proc", "/proc"]
    rules = _rules(policy, cwd)

    # Parents before children, so that the most specific rule is mounted last (on top).
    mounted: list[tuple[str, str, str]] = []  # (sandbox path, kind, source) in order
    remount: list[str] = []
    for dest in sorted(rules, key=lambda p: (p.rstrip("/").count("/"), p)):
        kind, src = rules[dest]
        if kind in ("ro", "rw", "hide") and not os.path.lexists(src):
            continue
        # What lies at `dest` before this rule: the host's own `dest` (under an identity bind),
        # other host content (under a bind from elsewhere), or nothing.
        under = next((m for m in reversed(mounted) if _is_within(dest, m[0]) and dest != m[0]),
                     None)
        host = under is not None and under[1] in ("ro", "rw")
        same = host and under[0] == under[2]
        if kind == "hide":
            if not host:
                continue  # nothing of the host there: already invisible
            if os.path.isdir(src):
                args += ["--tmpfs", dest]
                remount.append(dest)
            else:
                args += ["--ro-bind", "/dev/null", dest]  # nodev mount: opening it fails
        elif kind == "scratch":  # the sandbox's private, writable scratch space and HOME
            args += [*tmp_size, "--tmpfs", dest, "--dir", SCRATCH_HOME]
        elif kind == "link":
            if same:
                continue  # the bind around it shows the host's link
            args += ["--symlink", src, dest]
        else:
            if same and kind == "ro" and under[1] == "ro" and src == dest:
                continue  # the read-only bind around it already shows it
            args += ["--bind" if kind == "rw" else "--ro-bind", src, dest]
        mounted.append((dest, kind, src))
    args += [*shm_size, "--tmpfs", "/dev/shm"]
    return args, remount


def mounts(policy: Policy, cwd: str, bw: Bwrap | None = None) -> list[tuple[str, str, str]]:
    """What a kernel with ``policy`` in ``cwd`` sees: (what, sandbox path, host source) for
    each mount, in mount order; what is ``ro``, ``rw``, ``link``, ``hide``, ``tmpfs``, ``dir``,
    ``dev`` or ``proc`` (``python -m rl101.instructor.sandbox mounts`` prints them)."""
    args, remount = _mount_plan(policy, _real(cwd), bw or Bwrap(path="bwrap", size=True))
    names = {"--ro-bind": "ro", "--bind": "rw", "--symlink": "link", "--tmpfs": "tmpfs",
             "--dir": "dir", "--dev": "dev", "--proc": "proc"}
    out: list[tuple[str, str, str]] = []
    i = 0
    while i < len(args):
        op = args[i]
        if op == "--size":
            i += 2
            continue
        if op in ("--ro-bind", "--bind", "--symlink"):
            src, dest = args[i + 1], args[i + 2]
            i += 3
        else:
            src, dest = "", args[i + 1]
            i += 2
        hidden = (op == "--ro-bind" and src == "/dev/null") or (op == "--tmpfs" and dest in remount)
        out.append(("hide" if hidden else names[op], dest, src))
    return out


def _sandbox_env(policy: Policy) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if (k in _ENV_KEEP or k.startswith(_ENV_KEEP_PREFIXES)) and k not in _ENV_DROP}
    home = SCRATCH_HOME
    env.update({"HOME": home, "IPYTHONDIR": f"{home}/.ipython",
                "MPLCONFIGDIR": f"{home}/.config/matplotlib", "XDG_CACHE_HOME": f"{home}/.cache",
                "XDG_CONFIG_HOME": f"{home}/.config", "XDG_DATA_HOME": f"{home}/.local/share",
                "JUPYTER_RUNTIME_DIR": f"{home}/.local/share/jupyter/runtime",
                "TORCH_HOME": f"{home}/.cache/torch", "TMPDIR": "/tmp",
                "HYPOTHESIS_STORAGE_DIRECTORY": f"{home}/.hypothesis",
                "PYTHONDONTWRITEBYTECODE": "1",
                # ipykernel watches JPY_PARENT_PID; the grader's pid means nothing in the
                # sandbox's PID namespace, and 1 switches the watch off (the launcher watches
                # the grader instead, _watch_parent, and --die-with-parent follows the
                # launcher).
                "JPY_PARENT_PID": "1"})
    import site

    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        env["PYTHONUSERBASE"] = site.getuserbase()  # HOME moved: keep the host's user site
    if "USER" not in env:  # no /etc/passwd inside: getpass.getuser() reads these
        try:
            import pwd

            env["USER"] = pwd.getpwuid(os.getuid()).pw_name
        except (ImportError, KeyError):
            env["USER"] = env.get("LOGNAME", "user")
    env.setdefault("LOGNAME", env["USER"])
    # nothing that names this project: a kernel must not be able to tell that it is graded
    env = {k: v for k, v in env.items() if not k.startswith("RL101")}
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMEXPR_NUM_THREADS"):
        env.setdefault(var, str(policy.threads))
    env.setdefault("PATH", "/usr/local/bin:/usr/bin:/bin")
    return env


def bwrap_command(kernel_argv: list[str], *, policy: Policy, cwd: str,
                  connection_fd: int | None = None, info_fd: int | None = None,
                  bw: Bwrap | None = None) -> list[str]:
    """The full ``bwrap`` command line that runs ``kernel_argv`` in the sandbox.

    The kernel's connection file (read from ``connection_fd``) and its Unix sockets live in a
    small tmpfs of their own inside the sandbox, :data:`KERNEL_DIR`; the relay outside reaches
    the sockets through ``/proc/<pid>/root``, with the pid bwrap writes to ``info_fd``. Nothing of
    the host is writable from inside.
    """
    bw = bw or find_bwrap()
    cwd = _real(cwd)
    args = [bw.path]
    if bw.userns:
        args.append("--unshare-user")
        if bw.disable_userns:
            args.append("--disable-userns")
    args += ["--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts",
             "--unshare-cgroup-try", "--die-with-parent", "--cap-drop", "ALL"]
    # (no --hostname: the new UTS namespace keeps the host's name, not one that says "graded")
    if info_fd is not None:
        args += ["--info-fd", str(info_fd)]
    fs, remount = _mount_plan(policy, cwd, bw)
    args += fs
    args += [*(["--size", str(2**20)] if bw.size else []), "--tmpfs", KERNEL_DIR]
    if connection_fd is not None:
        args += ["--file", str(connection_fd), f"{KERNEL_DIR}/kernel.json"]
    # the hiding tmpfs mounts, /dev and the root itself (where bwrap made the mount points)
    # become read-only; /tmp and KERNEL_DIR are tmpfs mounts of their own and stay writable
    for path in remount:
        args += ["--remount-ro", path]
    args += ["--remount-ro", "/dev", "--remount-ro", "/", "--chdir", cwd, "--clearenv"]
    for k, v in sorted(_sandbox_env(policy).items()):
        args += ["--setenv", k, v]
    return [*args, "--", *kernel_argv]


def _set_limits(policy: Policy) -> None:
    """Resource limits of the sandboxed processes (runs in the child before exec)."""
    mb = 2**20
    # RLIMIT_DATA counts what a process allocates (heap, private anonymous maps: every numpy
    # array, every Python object); RLIMIT_AS also counts shared libraries and the 64 MiB malloc
    # arena each thread reserves (an idle ipykernel with torch maps ~1.7 GiB), so it only gets a
    # backstop, for shared anonymous maps, which RLIMIT_DATA does not see.
    data = policy.memory_mb * mb
    resource.setrlimit(resource.RLIMIT_DATA, (data, data))
    resource.setrlimit(resource.RLIMIT_AS, (data + _AS_HEADROOM_MB * mb,) * 2)
    resource.setrlimit(resource.RLIMIT_CPU, (policy.cpu_seconds, policy.cpu_seconds + 5))
    resource.setrlimit(resource.RLIMIT_FSIZE, (policy.file_mb * mb, policy.file_mb * mb))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


# RLIMIT_NPROC set inside the sandbox, once bwrap has made its user namespace: the count is then
# that namespace's own (set on bwrap itself, it would count every process of the grader's uid).
_NPROC_SHIM = ("import os, resource, sys; n = int(sys.argv[1]); "
               "resource.setrlimit(resource.RLIMIT_NPROC, (n, n)); "
               "os.execv(sys.argv[2], sys.argv[2:])")
_CGROUP_PREFIX = "rl101-kernel-"


class Cgroup:
    """A per-kernel cgroup that caps the sandbox's processes (``pids.max``), made next to the
    launcher's own cgroup: cgroup v2 where the ``pids`` controller is enabled for its children
    (then ``memory.max`` and ``cpu.max`` too where delegated), else the cgroup v1 ``pids``
    hierarchy. :meth:`create` returns ``None`` where neither is there and writable."""

    def __init__(self, path: str, version: int):
        self.path, self.version = path, version

    @staticmethod
    def _bases() -> list[tuple[int, str]]:
        """(version, directory of this process's cgroup) for a v2 mount and a v1 pids one."""
        own: dict[str, str] = {}
        try:
            for line in Path("/proc/self/cgroup").read_text().splitlines():
                _, controllers, path = line.split(":", 2)
                for c in controllers.split(",") if controllers else [""]:
                    own[c] = path
        except (OSError, ValueError):
            return []
        found: list[tuple[int, str]] = []
        try:
            lines = Path("/proc/self/mountinfo").read_text().splitlines()
        except OSError:
            return []
        for line in lines:
            left, _, right = line.partition(" - ")
            fields, rfields = left.split(), right.split()
            if len(fields) < 5 or len(rfields) < 3:
                continue
            root, mount, fstype, options = fields[3], fields[4], rfields[0], rfields[2]
            key = "" if fstype == "cgroup2" else "pids" if (
                fstype == "cgroup" and "pids" in options.split(",")) else None
            if key is None or key not in own:
                continue
            rel = own[key]
            if root != "/" and _is_within(rel, root):
                rel = rel[len(root.rstrip("/")):] or "/"
            path = os.path.normpath(mount + "/" + rel)
            found.append((2 if key == "" else 1, path))
            if key == "" and path != os.path.normpath(mount):
                # a leaf cgroup with processes in it cannot enable controllers for children
                # (cgroup v2's no-internal-process rule): a sibling group, then
                found.append((2, os.path.dirname(path)))
        return sorted(found, key=lambda vp: -vp[0])  # v2 first, own group before its parent

    @classmethod
    def create(cls, policy: Policy) -> Cgroup | None:
        for version, base in cls._bases():
            if version == 2:
                try:
                    enabled = Path(base, "cgroup.subtree_control").read_text().split()
                except OSError:
                    continue
                if "pids" not in enabled:
                    continue
            cls._sweep(base)
            path = os.path.join(base, f"{_CGROUP_PREFIX}{os.getpid()}-{os.urandom(3).hex()}")
            try:
                os.mkdir(path)
            except OSError:
                continue
            group = cls(path, version)
            try:
                group._write("pids.max", str(policy.max_procs))
            except OSError:
                group.remove(wait=0)
                continue
            if version == 2:
                # the whole sandbox: its data, its /tmp (tmpfs pages count) and the headroom
                total = (policy.memory_mb + policy.tmp_mb + _AS_HEADROOM_MB) * 2**20
                for name, value in (("memory.max", str(total)),
                                    ("memory.swap.max", "0"),
                                    ("cpu.max", f"{100000 * max(policy.threads, 1)} 100000")):
                    if os.path.exists(os.path.join(path, name)):
                        try:
                            group._write(name, value)
                        except OSError:
                            pass
            return group
        return None

    @staticmethod
    def _sweep(base: str) -> None:
        """Remove the empty groups of launchers that were killed outright (no cleanup ran)."""
        try:
            names = os.listdir(base)
        except OSError:
            return
        for name in names:
            if name.startswith(_CGROUP_PREFIX):
                pid = name[len(_CGROUP_PREFIX):].split("-")[0]
                if pid.isdigit() and not os.path.exists(f"/proc/{pid}"):
                    try:
                        os.rmdir(os.path.join(base, name))
                    except OSError:
                        pass

    def _write(self, name: str, value: str) -> None:
        with open(os.path.join(self.path, name), "w") as f:
            f.write(value)

    def enter(self) -> None:
        """Move the calling process into the group (in the child, before it execs bwrap)."""
        self._write("cgroup.procs", "0")

    def pids(self) -> list[int]:
        try:
            return [int(x) for x in Path(self.path, "cgroup.procs").read_text().split()]
        except (OSError, ValueError):
            return []

    def kill(self) -> None:
        """SIGKILL everything in the group (cgroup v2's ``cgroup.kill`` where there is one)."""
        try:
            self._write("cgroup.kill", "1")
            return
        except OSError:
            pass
        for pid in self.pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass

    def remove(self, wait: float = 5.0) -> None:
        """Kill what is left in the group and remove it (retrying while processes exit)."""
        import time

        deadline = time.monotonic() + wait
        while True:
            try:
                os.rmdir(self.path)
                return
            except FileNotFoundError:
                return
            except OSError:
                if time.monotonic() >= deadline:
                    return
            self.kill()
            time.sleep(0.05)


def process_cap(policy: Policy | None = None) -> str:
    """How ``max_procs`` is enforced here, in words (``check`` prints it)."""
    group = Cgroup.create(policy or Policy())
    if group is not None:
        group.remove()
        return f"cgroup v{group.version} pids.max ({os.path.dirname(group.path)})"
    if os.geteuid() == 0:
        return "NONE: no writable cgroup, and RLIMIT_NPROC does not bind root"
    return "RLIMIT_NPROC inside the sandbox (no writable cgroup)"


# ---------------------------------------------------------------------------------------------
# The launcher: connection relay + sandboxed kernel
# ---------------------------------------------------------------------------------------------


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(1 << 16):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        try:
            writer.close()
        except Exception:  # pragma: no cover - best effort
            pass


class _Relay:
    """Forward the grader's kernel endpoints (TCP or IPC) to the sandbox's Unix sockets.

    The sandbox has its own network namespace, so the kernel cannot listen on the loopback the
    grader connects to; it listens on Unix sockets in its private :data:`KERNEL_DIR` instead, and
    this relay, outside the sandbox, forwards each connection byte for byte (ZeroMQ does not
    mind). It reaches the sockets as ``/proc/<sandbox pid>/root/<KERNEL_DIR>/k-<n>``.
    """

    def __init__(self, info: dict, rpc_path: str | None = None):
        self.info = info
        self.rpc_path = rpc_path  # the grader's end of the test cells' data link
        self.servers: list[asyncio.base_events.Server] = []
        self.tasks: set[asyncio.Task] = set()
        self.root: str | None = None  # /proc/<pid>/root of the sandbox, once bwrap says
        self.ready = asyncio.Event()
        self.child_done = asyncio.Event()

    async def start(self) -> None:
        transport = self.info.get("transport", "tcp")
        for n, ch in enumerate(_CHANNELS, start=1):
            port = int(self.info[f"{ch}_port"])
            handler = self._handler(n)
            if transport == "tcp":
                sock = socket.socket(socket.AF_INET6 if ":" in self.info["ip"] else socket.AF_INET)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((self.info["ip"], port))
                server = await asyncio.start_server(handler, sock=sock)
            elif transport == "ipc":
                server = await asyncio.start_unix_server(handler, path=f"{self.info['ip']}-{port}")
            else:
                raise SandboxError(f"unsupported kernel transport {transport!r}")
            self.servers.append(server)
        if self.rpc_path:
            # the data link of rl101.instructor.trusted: the kernel listens on KERNEL_DIR/rpc
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.rpc_path)
            self.servers.append(await asyncio.start_unix_server(self._handler(RPC_SOCKET),
                                                                path=self.rpc_path))

    def _handler(self, n: int):
        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            task = asyncio.current_task()
            self.tasks.add(task)
            try:
                await self._forward(reader, writer, n)
            except asyncio.CancelledError:  # the kernel is gone: drop the connection quietly
                writer.close()
            finally:
                self.tasks.discard(task)

        return handle

    async def _forward(self, reader, writer, n) -> None:
        name = n if isinstance(n, str) else f"k-{n}"
        inner = None
        for _ in range(3000):  # the kernel may not be listening yet: retry for ~60 s
            if self.child_done.is_set():
                break
            if self.root is not None:
                try:
                    inner = await asyncio.open_unix_connection(f"{self.root}{KERNEL_DIR}/{name}")
                    break
                except (FileNotFoundError, ConnectionRefusedError):
                    pass
            await asyncio.sleep(0.02)
        if inner is None:
            writer.close()
            return
        ir, iw = inner
        await asyncio.gather(_pump(reader, iw), _pump(ir, writer))

    async def close(self) -> None:
        for server in self.servers:
            server.close()
        for task in list(self.tasks):
            task.cancel()
        if self.rpc_path:
            with contextlib.suppress(OSError):
                os.unlink(self.rpc_path)
        if self.info.get("transport") == "ipc":
            for ch in _CHANNELS:
                try:
                    os.unlink(f"{self.info['ip']}-{self.info[ch + '_port']}")
                except OSError:
                    pass


async def _read_info(relay: _Relay, fd: int) -> None:
    """bwrap's --info-fd: JSON with the sandbox's pid (as this side sees it)."""
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader()
    with os.fdopen(fd, "rb", buffering=0) as pipe:
        transport, _ = await loop.connect_read_pipe(
            lambda: asyncio.StreamReaderProtocol(reader), pipe)
        try:
            data = await reader.read()
        finally:
            transport.close()
    try:
        relay.root = f"/proc/{int(json.loads(data)['child-pid'])}/root"
    except (ValueError, KeyError, TypeError):
        _say(f"bwrap gave no sandbox pid: {data!r}")


def _say(message: str) -> None:
    """Tell the grader's stderr, if anyone still reads it: the launcher's stderr is often a pipe
    whose reader is gone (the grader was killed) or a closed terminal, and a failed write
    (``EPIPE``, ``EIO``, a closed stream) must never stop what comes after it."""
    try:
        print(f"rl101.instructor.sandbox: {message}", file=sys.stderr, flush=True)
    except (OSError, ValueError, AttributeError):
        pass


def _kill(proc, group: Cgroup | None) -> None:
    """SIGKILL the sandbox: bwrap (its PID namespace goes with it) and the cgroup's members."""
    if proc.returncode is None:
        try:
            proc.kill()
        except ProcessLookupError:
            pass
    if group is not None:
        group.kill()


async def _watch_parent(proc, parent: int, every: float = 0.5,
                        group: Cgroup | None = None) -> None:
    """Kill the sandbox when the process that started this launcher is gone.

    jupyter_client starts the launcher in a session of its own, so a grading process that is
    killed (SIGKILL, the OOM killer, a Dask worker taken down mid-shard, its terminal closed)
    does not take it along; bwrap's ``--die-with-parent`` only follows the launcher. Without this
    watch such a kernel would run on, orphaned, until the machine is rebooted (ipykernel's own
    watch of ``JPY_PARENT_PID`` cannot see the grader from inside the sandbox's PID namespace).
    The kill comes first, the message after it: the grader's stderr died with the grader.
    """
    while proc.returncode is None:
        await asyncio.sleep(every)
        if os.getppid() != parent and proc.returncode is None:
            _kill(proc, group)
            _say("the grading process is gone; stopped the kernel")
            return


async def _wall_clock(proc, seconds: float, group: Cgroup | None = None) -> None:
    """Kill the sandbox once it has run for ``seconds`` (a kernel that sleeps never reaches its
    CPU limit); no limit when ``seconds`` is 0."""
    if seconds <= 0:
        return
    await asyncio.sleep(seconds)
    if proc.returncode is None:
        _kill(proc, group)
        _say(f"the kernel ran for its {seconds:g} s wall-clock limit; stopped it")


def _grader_pid() -> int:
    """The grading process that started this launcher: jupyter_client's ``JPY_PARENT_PID``
    (set before the launcher runs, so a grader killed before this line is still noticed),
    else the current parent."""
    value = os.environ.get("JPY_PARENT_PID", "")
    return int(value) if value.isdigit() and int(value) > 1 else os.getppid()


async def _serve(argv_for, connection: bytes, info: dict, policy: Policy,
                 group: Cgroup | None = None, rpc_path: str | None = None) -> int:
    parent = _grader_pid()
    relay = _Relay(info, rpc_path=rpc_path)
    await relay.start()
    loop = asyncio.get_running_loop()
    conn_r, conn_w = os.pipe()
    info_r, info_w = os.pipe()
    try:
        os.write(conn_w, connection)  # a few hundred bytes: fits in the pipe
    finally:
        os.close(conn_w)
    argv = argv_for(conn_r, info_w)
    if os.environ.get("RL101_SANDBOX_DEBUG") == "1":
        _say(" ".join(argv))

    def prepare() -> None:  # in the child, before it execs bwrap
        if group is not None:
            group.enter()
        _set_limits(policy)

    # bwrap gets its own process group: a signal for the launcher's group (a stray SIGINT) must
    # not kill it; --die-with-parent still takes the sandbox down when the launcher dies.
    try:
        proc = await asyncio.create_subprocess_exec(
            *argv, preexec_fn=prepare, process_group=0, pass_fds=(conn_r, info_w))
    except (OSError, subprocess.SubprocessError) as exc:
        await relay.close()
        _say(f"could not start the sandbox: {exc}")
        return 70
    finally:
        os.close(conn_r)
        os.close(info_w)
    info_task = asyncio.ensure_future(_read_info(relay, info_r))
    watch_task = asyncio.ensure_future(_watch_parent(proc, parent, group=group))
    wall_task = asyncio.ensure_future(_wall_clock(proc, policy.wall_seconds, group))

    def stop(sig: int) -> None:
        if sig == signal.SIGTERM:
            if proc.returncode is None:
                proc.send_signal(signal.SIGTERM)
        else:  # SIGHUP: the terminal or session the launcher belongs to is gone
            _kill(proc, group)

    # Interrupts reach the kernel as messages (interrupt_mode "message"); a SIGINT sent to the
    # whole process group must not kill bwrap (and with it the kernel).
    loop.add_signal_handler(signal.SIGINT, lambda: None)
    loop.add_signal_handler(signal.SIGTERM, stop, signal.SIGTERM)
    loop.add_signal_handler(signal.SIGHUP, stop, signal.SIGHUP)
    rc = await proc.wait()
    relay.child_done.set()
    info_task.cancel()
    watch_task.cancel()
    wall_task.cancel()
    await relay.close()
    return rc if rc >= 0 else 128 - rc


def launch(args: argparse.Namespace) -> int:
    """Start the kernel named by the connection file inside the sandbox (kernelspec entry)."""
    # A write to a dead pipe must raise (and be ignored: _say), never kill the launcher before
    # it has torn the sandbox down (Python ignores SIGPIPE already; say so where it matters).
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    policy = Policy(hide=tuple(args.hide), expose=tuple(args.expose), memory_mb=args.memory_mb,
                    cpu_seconds=args.cpu_seconds, tmp_mb=args.tmp_mb, file_mb=args.file_mb,
                    threads=args.threads, writable_cwd=args.writable_cwd,
                    wall_seconds=args.wall_seconds, max_procs=args.max_procs)
    connection_file, kernel_args = args.connection_file, list(args.kernel_args)
    kernel = [sys.executable, "-m", "ipykernel_launcher"]

    if os.environ.get(UNSAFE_ENV) == "1":
        _say(f"WARNING: {UNSAFE_ENV}=1, running the kernel WITHOUT a sandbox (student code can "
             "read the whole course and use the network; no wall-clock or process limit)")
        _set_limits(policy)
        os.execv(sys.executable, [*kernel, "-f", connection_file, *kernel_args])

    try:
        bw = find_bwrap()
        with open(connection_file) as f:
            info = json.load(f)
        inner = {**info, "transport": "ipc", "ip": f"{KERNEL_DIR}/k"}
        for i, ch in enumerate(_CHANNELS, start=1):
            inner[f"{ch}_port"] = i
        kernel_argv = [*kernel, "-f", f"{KERNEL_DIR}/kernel.json", *kernel_args]
        cwd = os.getcwd()
        from rl101.instructor import kernel_view

        policy = replace(policy, package_view=str(kernel_view.ensure_view(
            extra=kernel_view.chapter_withheld(cwd))))
        group = Cgroup.create(policy)
        if group is None:  # the process cap falls back to RLIMIT_NPROC (not binding root)
            kernel_argv = [sys.executable, "-c", _NPROC_SHIM, str(policy.max_procs),
                           *kernel_argv]
            if os.geteuid() == 0:
                _say("WARNING: no writable cgroup here and RLIMIT_NPROC does not bind root: "
                     "the kernel's processes are not capped")

        def argv_for(connection_fd: int, info_fd: int) -> list[str]:
            return bwrap_command(kernel_argv, policy=policy, cwd=cwd, bw=bw,
                                 connection_fd=connection_fd, info_fd=info_fd)

        try:
            argv_for(0, 1)  # refuse (SandboxError) before listening on anything
            return asyncio.run(_serve(argv_for, json.dumps(inner).encode(), info, policy,
                                      group, rpc_path=rpc_socket_path(connection_file)))
        finally:
            if group is not None:
                group.remove()
    except SandboxError as exc:
        _say(f"refusing to start the kernel: {exc}")
        return 70


# ---------------------------------------------------------------------------------------------
# Kernelspecs
# ---------------------------------------------------------------------------------------------


def _spec(name: str, policy: Policy, display_name: str | None) -> dict:
    return {
        "argv": [sys.executable, "-m", "rl101.instructor.sandbox", "launch", *policy.to_args(),
                 "--", "{connection_file}"],
        "display_name": display_name or f"Python 3 (rl101 sandbox: {name})",
        "language": "python",
        "interrupt_mode": "message",
        "metadata": {"debugger": False, "rl101_sandbox": True},
    }


def _policy(course_root, hide, expose, memory_mb, cpu_seconds, tmp_mb, writable_cwd,
            wall_seconds: int = 3600, max_procs: int = 256) -> Policy:
    hidden = default_hidden_paths(course_root) if hide is None else [_real(p) for p in hide]
    hidden = _dedupe([*hidden, *(_real(p) for p in private_package_paths())])
    exposed = _dedupe([*default_exposed_paths(), *(_abs(p) for p in expose)])
    return Policy(hide=tuple(hidden), expose=tuple(exposed), memory_mb=memory_mb,
                  cpu_seconds=cpu_seconds, tmp_mb=tmp_mb, writable_cwd=writable_cwd,
                  wall_seconds=wall_seconds, max_procs=max_procs)


def _kernels_dir(prefix, user: bool) -> Path:
    if user:
        from jupyter_core.paths import jupyter_data_dir

        return Path(jupyter_data_dir()) / "kernels"
    prefix = prefix or os.environ.get(KERNELSPEC_PREFIX_ENV) or sys.prefix
    return Path(prefix) / "share" / "jupyter" / "kernels"


def _write_spec(spec_dir: Path, spec: dict) -> None:
    spec_dir.mkdir(parents=True, exist_ok=True)
    target = spec_dir / "kernel.json"
    text = json.dumps(spec, indent=1)
    if target.exists() and target.read_text() == text:
        return
    fd, tmp = tempfile.mkstemp(dir=spec_dir, prefix=".kernel-", suffix=".json")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, target)


def install_kernelspec(prefix: str | os.PathLike | None = None, name: str = KERNEL_NAME, *,
                       course_root: str | os.PathLike | None = None, memory_mb: int = 2048,
                       cpu_seconds: int = 600, tmp_mb: int = 256,
                       hide: list[str | os.PathLike] | None = None,
                       expose: list[str | os.PathLike] = (), writable_cwd: bool = False,
                       user: bool = False, display_name: str | None = None,
                       wall_seconds: int = 3600, max_procs: int = 256) -> Path:
    """Write the sandboxed kernelspec ``name``; return its directory.

    It goes to ``<prefix>/share/jupyter/kernels/<name>/kernel.json`` (``prefix`` defaults to
    ``$RL101_KERNELSPEC_PREFIX`` or ``sys.prefix``, i.e. the virtual environment), or to the
    user's Jupyter data directory with ``user=True``. The kernel sees :data:`SYSTEM_PATHS`, the
    Python installation and the ``rl101`` package (:func:`default_exposed_paths`), the
    submission it grades and what ``expose`` adds (read-only), nothing else; ``hide`` (default:
    :func:`default_hidden_paths` of ``course_root``) and ``rl101``'s instructor subpackage are
    covered where they lie inside any of those. ``wall_seconds`` ends the kernel after that
    long (0: never); ``max_procs`` caps its processes and threads (see :class:`Policy`).
    """
    policy = _policy(course_root, hide, expose, memory_mb, cpu_seconds, tmp_mb, writable_cwd,
                     wall_seconds, max_procs)
    spec_dir = _kernels_dir(prefix, user) / name
    _write_spec(spec_dir, _spec(name, policy, display_name))
    return spec_dir


def ensure_kernelspec(course_root: str | os.PathLike, *, prefix: str | os.PathLike | None = None,
                      memory_mb: int = 2048, cpu_seconds: int = 600, tmp_mb: int = 256,
                      hide: list[str | os.PathLike] | None = None,
                      expose: list[str | os.PathLike] = (), wall_seconds: int = 3600,
                      max_procs: int = 256) -> str:
    """Install (if needed) the sandboxed kernelspec for ``course_root``; return its name.

    Meant for ``course/nbgrader_config.py``: the name carries a hash of the policy, so two
    checkouts (or CI jobs) sharing one environment never overwrite each other's kernelspec, and
    the function checks that Jupyter resolves the name to this very spec (a stale spec of the same
    name earlier on the Jupyter path would otherwise win), failing loudly if not.
    """
    policy = _policy(course_root, hide, expose, memory_mb, cpu_seconds, tmp_mb, False,
                     wall_seconds, max_procs)
    digest = hashlib.sha256(json.dumps(policy.to_args()).encode()).hexdigest()[:10]
    name = f"{KERNEL_NAME}-{digest}"
    spec = _spec(name, policy, f"Python 3 (rl101 sandbox for {_real(course_root)})")
    spec_dir = _kernels_dir(prefix, False) / name
    try:
        _write_spec(spec_dir, spec)
    except PermissionError:
        if prefix is not None or os.environ.get(KERNELSPEC_PREFIX_ENV):
            raise
        spec_dir = _kernels_dir(None, True) / name  # sys.prefix is read-only: the user's dir
        _write_spec(spec_dir, spec)
    from jupyter_client.kernelspec import KernelSpecManager

    found = KernelSpecManager().find_kernel_specs().get(name)
    if found is None or _real(found) != _real(spec_dir):
        raise SandboxError(
            f"wrote the sandbox kernelspec to {spec_dir}, but Jupyter resolves {name!r} to "
            f"{found}; put {spec_dir.parent.parent} on JUPYTER_PATH or remove the other one"
        )
    return name


# ---------------------------------------------------------------------------------------------
# check
# ---------------------------------------------------------------------------------------------

_CHECK_SCRIPT = r"""
import json, os, socket, sys
shown, hidden, unlisted, port = sys.argv[1:5]
r = {}
for key, path in (("exposed_file", shown), ("hidden_file", hidden), ("unlisted_file", unlisted)):
    try:
        open(path).read(); r[key] = "READABLE"
    except OSError as e:
        r[key] = type(e).__name__
try:
    socket.create_connection(("127.0.0.1", int(port)), timeout=2).close()
    r["host_port"] = "CONNECTED"
except OSError as e:
    r["host_port"] = type(e).__name__
try:
    open("/etc/rl101-sandbox-probe", "w"); r["write_root"] = "WRITABLE"
except OSError as e:
    r["write_root"] = type(e).__name__
caps = [l.split()[1] for l in open("/proc/self/status") if l.startswith("CapEff")]
r["capabilities"] = caps[0] if caps else "?"
print(json.dumps(r))
"""


def check(kernel: str | None = None, verbose: bool = True) -> bool:
    """Print whether bwrap is installed and isolates as it should; ``True`` if it does."""
    say = print if verbose else (lambda *a, **k: None)
    if os.environ.get(UNSAFE_ENV) == "1":
        say(f"WARNING: {UNSAFE_ENV}=1 is set: sandboxed kernels run WITHOUT a sandbox")
    try:
        bw = find_bwrap()
    except SandboxError as exc:
        say(f"FAIL: {exc}")
        return False
    say(f"bwrap: {bw.path} ({bw.version}); user namespace: {bw.userns}; "
        f"nested namespaces disabled: {bw.disable_userns}; tmpfs size limit: {bw.size}")
    for p in bw.problems:
        say(f"note: {p}")
    say(f"process cap (max_procs): {process_cap()}")
    ok = True
    with tempfile.TemporaryDirectory(prefix="rl101-check-") as tmp, \
            socket.socket() as server:
        # shown/ is exposed, shown/hidden/ hidden inside it, other/ neither (so: absent)
        files = {name: os.path.join(tmp, *name.split("/"), "file.txt")
                 for name in ("shown", "shown/hidden", "other")}
        for path in files.values():
            os.makedirs(os.path.dirname(path))
            Path(path).write_text("secret")
        os.makedirs(os.path.join(tmp, "cwd"))
        server.bind(("127.0.0.1", 0))
        server.listen()
        policy = Policy(hide=(os.path.dirname(files["shown/hidden"]),),
                        expose=(*default_exposed_paths(), os.path.dirname(files["shown"])),
                        memory_mb=1024, cpu_seconds=20)
        argv = bwrap_command([sys.executable, "-c", _CHECK_SCRIPT, files["shown"],
                              files["shown/hidden"], files["other"],
                              str(server.getsockname()[1])],
                             policy=policy, cwd=os.path.join(tmp, "cwd"), bw=bw)
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=60,
                              preexec_fn=lambda: _set_limits(policy))
        if proc.returncode != 0:
            say(f"FAIL: the sandbox did not run Python: {proc.stderr.strip()}")
            return False
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        absent = ("FileNotFoundError", "PermissionError")
        expect = {"exposed_file": ("READABLE",), "hidden_file": absent, "unlisted_file": absent,
                  "host_port": ("ConnectionRefusedError", "OSError", "TimeoutError"),
                  "write_root": ("OSError", "PermissionError"), "capabilities": ("0" * 16,)}
        for key, good in expect.items():
            status = "ok" if result[key] in good else "FAIL"
            ok &= status == "ok"
            say(f"{status}: {key}: {result[key]}")
    if kernel is not None:
        ok &= _check_kernel(kernel, say)
    say("sandbox OK" if ok else "sandbox NOT OK")
    return ok


def _check_kernel(name: str, say) -> bool:
    import time

    from jupyter_client.manager import start_new_kernel

    t0 = time.perf_counter()
    cwd = tempfile.mkdtemp(prefix="rl101-check-")
    try:
        km, kc = start_new_kernel(kernel_name=name, startup_timeout=60, cwd=cwd)
    except Exception as exc:
        say(f"FAIL: kernel {name!r} did not start: {exc}")
        shutil.rmtree(cwd, ignore_errors=True)
        return False
    try:
        t1 = time.perf_counter()
        reply = kc.execute_interactive("import os; print(os.getcwd())",
                                       timeout=30, output_hook=lambda msg: None)
        ok = reply["content"]["status"] == "ok"
        say(f"{'ok' if ok else 'FAIL'}: kernel {name!r} started in {t1 - t0:.2f} s and ran code")
        return ok
    finally:
        kc.stop_channels()
        km.shutdown_kernel()
        shutil.rmtree(cwd, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m rl101.instructor.sandbox",
                                     description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("check", help="is bubblewrap installed and functional?")
    p.add_argument("--kernel", help="also start this kernelspec and run code in it")

    p = sub.add_parser("mounts", help="print what a grading kernel sees of this machine")
    p.add_argument("--course-root", help="the nbgrader course root (hidden, with its repository)")
    p.add_argument("--cwd", help="the kernel's working directory (default: a submission's "
                   "autograded/<student>/<assignment> folder under the course root, or here)")

    for name, helptext in (("launch", "start a kernel in the sandbox (kernelspec argv)"),
                           ("install", "write the sandboxed kernelspec")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--memory-mb", type=int, default=2048,
                       help="data (heap) limit per process, MiB (default 2048)")
        p.add_argument("--cpu-seconds", type=int, default=600,
                       help="CPU-time limit per process (default 600)")
        p.add_argument("--tmp-mb", type=int, default=256, help="size of /tmp, MiB")
        p.add_argument("--wall-seconds", type=int, default=3600,
                       help="wall-clock limit of the whole kernel, s (default 3600; 0: none)")
        p.add_argument("--max-procs", type=int, default=256,
                       help="processes and threads of the whole sandbox (default 256)")
        p.add_argument("--hide", action="append", default=[], metavar="PATH",
                       help="also hide PATH where it lies inside a shown one (repeatable)")
        p.add_argument("--expose", action="append", default=[], metavar="PATH",
                       help="also show PATH, read-only (repeatable; nothing is shown that is "
                       "not a system path, the Python installation, rl101 or the submission)")
        p.add_argument("--writable-cwd", action="store_true",
                       help="let the kernel write to its working directory")
        if name == "launch":
            p.add_argument("--file-mb", type=int, default=256)
            p.add_argument("--threads", type=int, default=1)
            p.add_argument("connection_file")
            p.add_argument("kernel_args", nargs=argparse.REMAINDER)
        else:
            p.add_argument("--course-root", help="the nbgrader course root to hide (with the "
                           "repository holding it) where a shown path contains it; home "
                           "directories are hidden in any case")
            p.add_argument("--name", default=KERNEL_NAME)
            p.add_argument("--prefix", help="install under PREFIX/share/jupyter/kernels")
            p.add_argument("--user", action="store_true", help="install for this user")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "check":
        return 0 if check(kernel=args.kernel) else 1
    if args.command == "launch":
        return launch(args)
    if args.command == "mounts":
        policy = _policy(args.course_root, None, (), 2048, 600, 256, False)
        cwd = args.cwd or (os.path.join(args.course_root, "autograded", "STUDENT", "ASSIGNMENT")
                           if args.course_root else os.getcwd())
        for what, dest, src in mounts(policy, cwd):
            print(f"{what:6} {dest}" + (f"  <- {src}" if src and src != dest else ""))
        if not os.path.isdir(cwd):
            print(f"ro     {_real(cwd)}  (the submission being graded)")
        print(f"tmpfs  {KERNEL_DIR}  (the kernel's connection file and sockets)")
        return 0
    hide = [*default_hidden_paths(args.course_root), *args.hide]
    spec_dir = install_kernelspec(args.prefix, args.name, course_root=args.course_root,
                                  memory_mb=args.memory_mb, cpu_seconds=args.cpu_seconds,
                                  tmp_mb=args.tmp_mb, hide=hide, expose=args.expose,
                                  writable_cwd=args.writable_cwd, user=args.user,
                                  wall_seconds=args.wall_seconds, max_procs=args.max_procs)
    print(f"installed kernelspec {args.name!r} in {spec_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
