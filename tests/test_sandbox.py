"""The grading sandbox (rl101.instructor.sandbox): student code cannot read the course, reach the
network, or take the machine down, through a real Jupyter kernel and through a real ``nbgrader
autograde``; with a default-deny file system, a copied course graded while rl101 is installed
editable from the instructor's checkout shows neither course's sources nor the grader's home.

Needs bubblewrap (``apt-get install -y bubblewrap``); the tests that need it skip, saying so, when
``bwrap`` is not installed. Nothing is installed outside ``tmp_path``: kernelspecs go to a
temporary prefix found through ``JUPYTER_PATH``.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import nbformat
import pytest

from rl101.instructor import sandbox

needs_bwrap = pytest.mark.skipif(
    shutil.which("bwrap") is None,
    reason="bubblewrap (bwrap) is not installed: apt-get install -y bubblewrap",
)

SECRET = "SOLUTION-AND-HIDDEN-TESTS"


# ---------------------------------------------------------------------------------------------
# a course on disk and kernelspecs for it
# ---------------------------------------------------------------------------------------------


def _notebook(text: str):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(text)]
    return nbformat.writes(nb)


def make_course(root: Path) -> Path:
    """An nbgrader course tree with one secret in every place a student must not look."""
    files = {
        "nbgrader_config.py": "c = get_config()\n",
        "gradebook.db": SECRET,
        "source/ps1/ps1.ipynb": _notebook(f"answer = 42  # {SECRET}"),
        "release/ps1/ps1.ipynb": _notebook("answer = None"),
        "submitted/alice/ps1/ps1.ipynb": _notebook("answer = 41"),
        "submitted/bob/ps1/ps1.ipynb": _notebook(f"answer = 42  # bob's work {SECRET}"),
        "autograded/alice/ps1/ps1.ipynb": _notebook("answer = 41  # ALICE"),
        "autograded/alice/ps1/data.csv": "x,y\n1,ALICE-DATA\n",
        "autograded/bob/ps1/ps1.ipynb": _notebook(f"answer = 42  # {SECRET}"),
        "feedback/bob/ps1/ps1.html": SECRET,
    }
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


@pytest.fixture(scope="module")
def course(tmp_path_factory) -> Path:
    return make_course(tmp_path_factory.mktemp("sandbox") / "course")


@pytest.fixture(scope="module")
def kernels(course, tmp_path_factory):
    """Kernelspecs in a temporary Jupyter path: the normal one, one with 3 s of CPU, one with
    3 s of wall-clock time and one with 64 processes."""
    prefix = tmp_path_factory.mktemp("jupyter")
    sandbox.install_kernelspec(prefix, "rl101-sandbox-test", course_root=course)
    sandbox.install_kernelspec(prefix, "rl101-sandbox-test-cpu", course_root=course,
                               cpu_seconds=3)
    sandbox.install_kernelspec(prefix, "rl101-sandbox-test-wall", course_root=course,
                               wall_seconds=3)
    sandbox.install_kernelspec(prefix, "rl101-sandbox-test-procs", course_root=course,
                               max_procs=64)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(prefix / "share" / "jupyter"))
        mp.setenv("RL101TEST_API_TOKEN", "hunter2")  # must not reach the kernel
        yield "rl101-sandbox-test"


@dataclass
class Result:
    status: str
    stdout: str
    ename: str | None


class Kernel:
    """A kernel started through jupyter_client, as nbclient / nbgrader start it."""

    def __init__(self, name: str, cwd: Path):
        from jupyter_client.manager import start_new_kernel

        t0 = time.perf_counter()
        self.km, self.kc = start_new_kernel(kernel_name=name, cwd=str(cwd), startup_timeout=60)
        self.startup = time.perf_counter() - t0

    def run(self, code: str, timeout: float = 30) -> Result:
        out: list[str] = []
        errors: list[str] = []

        def hook(msg):
            if msg["msg_type"] == "stream":
                out.append(msg["content"]["text"])
            elif msg["msg_type"] == "error":
                errors.append(msg["content"]["ename"])

        reply = self.kc.execute_interactive(textwrap.dedent(code), timeout=timeout,
                                            output_hook=hook)
        content = reply["content"]
        return Result(content["status"], "".join(out),
                      content.get("ename") or (errors[0] if errors else None))

    def close(self) -> None:
        self.kc.stop_channels()
        self.km.shutdown_kernel(now=not self.km.is_alive())


@pytest.fixture(scope="module")
def kernel(kernels, course):
    k = Kernel(kernels, course / "autograded" / "alice" / "ps1")
    yield k
    k.close()


# ---------------------------------------------------------------------------------------------
# without bubblewrap: the command line, and failing closed
# ---------------------------------------------------------------------------------------------


def _mount_ops(argv: list[str]) -> list[tuple[str, ...]]:
    """bwrap's file-system operations in order: (op, src, dest) or (op, dest)."""
    ops, i = [], 0
    while i < len(argv) and argv[i] != "--":
        op = argv[i]
        if op in ("--ro-bind", "--bind", "--symlink"):
            ops.append((op, argv[i + 1], argv[i + 2]))
            i += 3
        elif op in ("--tmpfs", "--dir", "--remount-ro", "--dev", "--proc", "--chdir"):
            ops.append((op, argv[i + 1]))
            i += 2
        else:
            i += 1
    return ops


def test_mount_plan_is_default_deny(tmp_path):
    root = make_course(tmp_path / "course")
    cwd = root / "autograded" / "alice" / "ps1"
    policy = sandbox.Policy(hide=(str(root),), expose=(str(root / "release"),))
    bw = sandbox.Bwrap(path="bwrap", userns=True, disable_userns=True, size=True)
    argv = sandbox.bwrap_command(["python"], policy=policy, cwd=str(cwd), bw=bw)
    joined = " ".join(argv)
    for flag in ("--unshare-net", "--unshare-pid", "--cap-drop ALL", "--die-with-parent",
                 "--disable-userns", "--clearenv"):
        assert flag in joined
    ops = _mount_ops(argv)
    binds = {op[2]: op[1] for op in ops if op[0] in ("--ro-bind", "--bind")}
    # nothing of the host but the system paths, what the policy exposes and the cwd
    assert "/" not in binds and "/etc" not in binds and "/home" not in binds
    assert set(binds) - set(sandbox.SYSTEM_PATHS) == {str(root / "release"), str(cwd),
                                                       str(cwd / "ps1.ipynb")}
    assert binds[str(cwd / "ps1.ipynb")] == "/dev/null"  # the notebook being graded: unreadable
    assert ("--ro-bind", str(cwd), str(cwd)) in ops  # the submission, read-only
    assert ("--tmpfs", "/tmp") in ops and ("--dir", sandbox.SCRATCH_HOME) in ops
    assert str(root) not in [op[-1] for op in ops if op[0] == "--tmpfs"]  # absent: no tmpfs
    assert ops[-2:] == [("--remount-ro", "/"), ("--chdir", str(cwd))]
    with pytest.raises(sandbox.SandboxError, match="hidden"):
        sandbox.bwrap_command(["python"], policy=policy, cwd=str(root), bw=bw)
    with pytest.raises(sandbox.SandboxError, match="whole file system"):
        sandbox.bwrap_command(["python"], policy=sandbox.Policy(expose=("/",)), cwd=str(cwd),
                              bw=bw)


def test_mount_plan_most_specific_rule_wins(tmp_path):
    """Hidden paths inside an exposed one are covered; a path exposed inside them comes back."""
    root = make_course(tmp_path / "course")
    cwd = root / "autograded" / "alice" / "ps1"
    (root / "source" / "ps1" / "data").mkdir()
    policy = sandbox.Policy(hide=(str(root / "source"), str(root / "gradebook.db"),
                                  str(root / "autograded")),
                            expose=(str(root), str(root / "source" / "ps1" / "data")))
    bw = sandbox.Bwrap(path="bwrap", userns=True, disable_userns=True, size=True)
    ops = _mount_ops(sandbox.bwrap_command(["python"], policy=policy, cwd=str(cwd), bw=bw))
    order = {op[-1]: i for i, op in enumerate(ops) if op[0] in ("--ro-bind", "--tmpfs")}
    assert ("--ro-bind", str(root), str(root)) in ops
    assert ("--tmpfs", str(root / "source")) in ops
    assert ("--remount-ro", str(root / "source")) in ops
    assert ("--ro-bind", "/dev/null", str(root / "gradebook.db")) in ops  # a hidden file
    assert order[str(root)] < order[str(root / "source")] < order[str(root / "source/ps1/data")]
    assert order[str(root / "autograded")] < order[str(cwd)]  # the submission comes back on top
    # a path exposed under another name (a symbolic link) is hidden there too
    (tmp_path / "alias").symlink_to(root)
    policy = sandbox.Policy(hide=(str(root / "source"),), expose=(str(tmp_path / "alias"),))
    ops = _mount_ops(sandbox.bwrap_command(["python"], policy=policy, cwd=str(cwd), bw=bw))
    assert ("--ro-bind", str(root), str(tmp_path / "alias")) in ops
    assert ("--tmpfs", str(tmp_path / "alias" / "source")) in ops


def test_default_policy_exposes_the_package_not_its_checkout():
    import rl101

    exposed = sandbox.default_exposed_paths()
    pkg = str(Path(rl101.__file__).resolve().parent)
    assert pkg in exposed and os.path.realpath(sys.prefix) in exposed
    checkout = str(Path(pkg).parent)
    assert checkout not in exposed and "/" not in exposed
    for p in exposed:  # nothing exposed contains a course
        assert not (Path(p) / "course" / "source").exists(), p
    assert os.path.join(pkg, "instructor") in sandbox.private_package_paths()


def test_default_policy_hides_the_course_and_its_repository(tmp_path):
    repo = tmp_path / "repo"
    (repo / ".git").mkdir(parents=True)
    root = make_course(repo / "course")
    hidden = sandbox.default_hidden_paths(root)
    assert str(root.resolve()) in hidden and str(repo.resolve()) in hidden
    assert str((repo / ".git").resolve()) in hidden
    assert os.path.realpath(os.path.expanduser("~")) in hidden


def test_launcher_fails_closed_without_bwrap(tmp_path):
    env = {**os.environ, "PATH": str(tmp_path)}  # no bwrap on this PATH
    env.pop(sandbox.UNSAFE_ENV, None)
    proc = subprocess.run(
        [sys.executable, "-m", "rl101.instructor.sandbox", "launch", "--",
         str(tmp_path / "kernel.json")],
        env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode != 0
    assert "bubblewrap" in proc.stderr and sandbox.UNSAFE_ENV in proc.stderr
    check = subprocess.run([sys.executable, "-m", "rl101.instructor.sandbox", "check"], env=env,
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 1 and "FAIL" in check.stdout


def test_unsafe_opt_out_runs_unsandboxed_and_says_so(tmp_path, monkeypatch):
    root = make_course(tmp_path / "course")
    sandbox.install_kernelspec(tmp_path / "jp", "rl101-sandbox-unsafe", course_root=root)
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jp" / "share" / "jupyter"))
    monkeypatch.setenv(sandbox.UNSAFE_ENV, "1")
    k = Kernel("rl101-sandbox-unsafe", root / "autograded" / "alice" / "ps1")
    try:
        r = k.run(f"print(open({str(root / 'gradebook.db')!r}).read())")
        assert r.status == "ok" and SECRET in r.stdout  # no isolation: development only
    finally:
        k.close()


# ---------------------------------------------------------------------------------------------
# a sandboxed kernel
# ---------------------------------------------------------------------------------------------


@needs_bwrap
def test_check_command_passes():
    proc = subprocess.run([sys.executable, "-m", "rl101.instructor.sandbox", "check"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "sandbox OK" in proc.stdout


@needs_bwrap
def test_kernel_computes_and_imports_the_course_libraries(kernel):
    r = kernel.run("""
        import os
        import numpy as np, rl101, rl101.dp
        print(int(np.arange(10).sum()), os.environ.get("RL101_SANDBOXED"))
    """)
    assert r.status == "ok", r
    assert r.stdout.split() == ["45", "None"]  # nothing tells the kernel that it is graded


@needs_bwrap
def test_kernel_reads_its_own_folder_but_not_the_notebook_being_graded(kernel, course):
    # (the notebook nbgrader runs holds the hidden tests by then; data files next to it are
    # the student's to read)
    assert "ALICE" in (course / "autograded" / "alice" / "ps1" / "ps1.ipynb").read_text()
    r = kernel.run("import os; print(os.getcwd()); print(open('data.csv').read())")
    assert r.status == "ok" and "ALICE-DATA" in r.stdout, r
    r = kernel.run("open('ps1.ipynb').read()")
    assert r.status == "error" and r.ename in ("PermissionError", "FileNotFoundError"), r


@needs_bwrap
@pytest.mark.parametrize("rel", [
    "source/ps1/ps1.ipynb",
    "gradebook.db",
    "submitted/bob/ps1/ps1.ipynb",
    "autograded/bob/ps1/ps1.ipynb",
    "feedback/bob/ps1/ps1.html",
    "nbgrader_config.py",
])
def test_hidden_files_cannot_be_opened(kernel, course, rel):
    host = course / rel
    assert host.exists()  # it is there, outside the sandbox
    for path in (str(host), os.path.relpath(host, course / "autograded" / "alice" / "ps1")):
        r = kernel.run(f"open({path!r}).read()")
        assert r.status == "error" and r.ename in ("FileNotFoundError", "PermissionError"), r


@needs_bwrap
def test_other_students_are_invisible(kernel, course):
    r = kernel.run(f"""
        import os
        print(os.listdir({str(course / 'autograded')!r}))
        try:
            os.listdir({str(course / 'submitted')!r})
        except FileNotFoundError:
            print("no submitted")
    """)
    assert r.status == "ok", r
    assert r.stdout.split("\n")[:2] == ["['alice']", "no submitted"]


@needs_bwrap
def test_no_network(kernel):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        server.settimeout(0.5)
        port = server.getsockname()[1]
        r = kernel.run(f"import socket; socket.create_connection(('127.0.0.1', {port}), timeout=2)")
        assert r.status == "error" and r.ename == "ConnectionRefusedError", r
        with pytest.raises(socket.timeout):
            server.accept()  # nothing arrived on the host
    r = kernel.run("import socket; socket.create_connection(('192.0.2.1', 80), timeout=2)")
    assert r.status == "error" and r.ename in ("OSError", "TimeoutError"), r


@needs_bwrap
def test_file_system_is_read_only_except_tmp(kernel, course):
    for path in (course / "injected.py", course / "autograded" / "alice" / "ps1" / "x.txt",
                 Path(sys.prefix) / "injected.py", Path("/etc/injected"), Path("/injected")):
        r = kernel.run(f"open({str(path)!r}, 'w')")
        # (a course under /tmp lies in the sandbox's own scratch /tmp there: writable, private)
        if not (path.parent == course and sandbox._is_within(str(course), "/tmp")):
            assert r.status == "error" and r.ename in ("OSError", "PermissionError",
                                                       "FileNotFoundError"), (path, r)
        assert not path.exists()  # nothing reached the host
    scratch = "/tmp/rl101-sandbox-scratch-test.txt"
    r = kernel.run(f"open({scratch!r}, 'w').write('ok'); print(open({scratch!r}).read())")
    assert r.status == "ok" and r.stdout.strip() == "ok"
    assert not Path(scratch).exists()  # the sandbox's /tmp is its own


@needs_bwrap
def test_no_privileges_and_no_secrets_in_the_environment(kernel):
    r = kernel.run("""
        import os
        status = dict(line.split(":", 1) for line in open("/proc/self/status"))
        print(status["CapEff"].strip(), status["NoNewPrivs"].strip())
        print(os.environ.get('RL101TEST_API_TOKEN'))
        try:
            open("/etc/shadow").read()
            print("shadow READ")
        except OSError as e:
            print("shadow", type(e).__name__)
    """)
    assert r.status == "ok", r
    assert r.stdout.split()[:3] == ["0000000000000000", "1", "None"]
    if os.path.exists("/etc/shadow"):
        assert r.stdout.split()[3:] in (["shadow", "PermissionError"],
                                        ["shadow", "FileNotFoundError"])


@needs_bwrap
def test_interrupt_reaches_the_kernel(kernel):
    kernel.kc.execute("import time; time.sleep(60)")
    time.sleep(0.5)
    t0 = time.perf_counter()
    kernel.km.interrupt_kernel()
    while True:
        msg = kernel.kc.get_iopub_msg(timeout=10)
        if msg["msg_type"] == "error":
            assert msg["content"]["ename"] == "KeyboardInterrupt"
            break
    assert time.perf_counter() - t0 < 5
    assert kernel.kc.get_shell_msg(timeout=10)["content"]["status"] == "error"
    for _ in range(3):  # ipykernel aborts a request that arrives right after an error
        r = kernel.run("print(1 + 1)")
        if r.status != "aborted":
            break
    assert r.status == "ok" and r.stdout.strip() == "2"


@needs_bwrap
def test_memory_bomb_gets_memory_error(kernels, course):
    k = Kernel(kernels, course / "autograded" / "alice" / "ps1")
    try:
        r = k.run("work = bytearray(512 * 2**20); print(len(work) // 2**20)")
        assert r.status == "ok" and r.stdout.strip() == "512", r  # honest work fits
        r = k.run("del work; blob = bytearray(8 * 2**30)")
        if k.km.is_alive():
            assert r.status == "error" and r.ename == "MemoryError", r
            r = k.run("import mmap; shared = mmap.mmap(-1, 8 * 2**30)")  # RLIMIT_DATA misses it
            assert r.status == "error" and r.ename in ("OSError", "MemoryError"), r
            assert k.run("print(6 * 7)").stdout.strip() == "42"  # and the kernel goes on
    finally:
        k.close()


@needs_bwrap
def test_cpu_limit_kills_a_runaway_kernel(kernels, course):
    k = Kernel(kernels + "-cpu", course / "autograded" / "alice" / "ps1")
    try:
        k.kc.execute("while True: pass")
        deadline = time.monotonic() + 60  # 3 s of CPU: longer on a loaded machine
        while k.km.is_alive() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not k.km.is_alive()
    finally:
        k.close()


@needs_bwrap
def test_processes_die_with_the_kernel(kernels, course):
    k = Kernel(kernels, course / "autograded" / "alice" / "ps1")
    marker = "987123"
    try:
        r = k.run(f"import subprocess; subprocess.Popen(['sleep', '{marker}'], "
                  "start_new_session=True)")
        assert r.status == "ok", r
    finally:
        k.close()

    def leftovers():
        found = []
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                if marker.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                    found.append(pid)
            except OSError:
                pass
        return found

    deadline = time.monotonic() + 5
    while leftovers() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert leftovers() == []


GRADER_THAT_DIES = r"""
import os, sys, time
from jupyter_client.manager import KernelManager
name, cwd, marker, ready = sys.argv[1:5]
from jupyter_core.paths import jupyter_runtime_dir
os.makedirs(jupyter_runtime_dir(), exist_ok=True)
km = KernelManager(kernel_name=name,
                   connection_file=os.path.join(jupyter_runtime_dir(), "kernel-%s.json" % marker))
km.start_kernel(cwd=cwd)
kc = km.client()
kc.start_channels()
kc.wait_for_ready(timeout=60)
kc.execute_interactive("import subprocess; subprocess.Popen(['sleep', %r])" % marker,
                       timeout=30, output_hook=lambda msg: None)
with open(ready, "w") as f:
    f.write(str(km.provisioner.process.pid))
while True:  # wait to be killed
    time.sleep(1)
"""


def _processes(*words: str) -> list[int]:
    """Live processes whose command line contains any of ``words``."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z" and any(w.encode() in cmd for w in words):
            found.append(int(pid))
    return found


def _gone_within(words: tuple[str, ...], seconds: float) -> float | None:
    """Seconds until no process matches ``words`` (None: still there after ``seconds``)."""
    t0 = time.monotonic()
    while _processes(*words):
        if time.monotonic() - t0 > seconds:
            return None
        time.sleep(0.05)
    return time.monotonic() - t0


@needs_bwrap
@pytest.mark.parametrize("output", ["pipe", "file", "terminal"])
def test_a_killed_grader_does_not_leave_its_kernel_running(kernels, tmp_path, output):
    """SIGKILL the process that started a sandboxed kernel (a Dask worker taken down mid-shard,
    the OOM killer, a closed terminal) while its stderr, which the launcher shares, is a pipe
    nobody reads any more, a file, or a terminal that is gone: the launcher notices within
    seconds and the sandbox goes with it (a launcher that wrote to the dead pipe before killing
    used to die of the write and leave the kernel running for ever)."""
    import signal

    cwd = tmp_path / "submission"  # unique: bwrap's --chdir names it, the launcher's cwd too
    cwd.mkdir()
    marker = str(900000 + os.getpid() % 1000 * 100 + len(output))
    script, ready = tmp_path / "grader.py", tmp_path / "ready"
    script.write_text(GRADER_THAT_DIES)
    argv = [sys.executable, str(script), kernels, str(cwd), marker, str(ready)]
    env = {**os.environ, "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime")}
    master = log = None
    if output == "pipe":  # a log collector / capture_output=True
        grader = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    elif output == "file":
        log = open(tmp_path / "grader.log", "wb")
        grader = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                  stderr=subprocess.STDOUT)
    else:  # an interactive session on a terminal of its own (setsid, controlling pty)
        import pty

        master, slave = pty.openpty()

        def controlling_tty():
            import fcntl
            import termios

            fcntl.ioctl(0, termios.TIOCSCTTY, 0)

        grader = subprocess.Popen(argv, env=env, stdin=slave, stdout=slave, stderr=slave,
                                  start_new_session=True, preexec_fn=controlling_tty)
        os.close(slave)
    # the kernel's child, bwrap (--chdir), the launcher (its connection file in the runtime dir)
    words = (marker, str(cwd), str(tmp_path / "runtime"))
    try:
        deadline = time.monotonic() + 90
        while not ready.exists() or not ready.read_text():
            assert grader.poll() is None, f"the grader died: {grader.returncode}"
            assert time.monotonic() < deadline, "the kernel did not start"
            time.sleep(0.1)
        launcher = int(ready.read_text())
        assert _processes(marker), "the kernel's child did not start"
        assert launcher in _processes(str(tmp_path / "runtime"))
        # the grader's output goes away with it: nobody reads the pipe, the terminal closes
        if output == "pipe":
            grader.stdout.close()
            grader.stderr.close()
        elif output == "terminal":
            os.close(master)
            master = None
        t0 = time.monotonic()
        try:
            grader.send_signal(signal.SIGKILL)
        except ProcessLookupError:  # (the closed terminal's SIGHUP got there first)
            pass
        grader.wait(10)
        elapsed = _gone_within(words, 15)
        assert elapsed is not None, (f"the sandboxed kernel outlived its grader: "
                                     f"{_processes(*words)}")
        print(f"{output}: kernel gone {time.monotonic() - t0:.2f} s after the grader's SIGKILL")
    finally:
        if grader.poll() is None:
            grader.kill()
        for pid in _processes(*words):
            os.kill(pid, signal.SIGKILL)
        if master is not None:
            os.close(master)
        if log is not None:
            log.close()


@needs_bwrap
def test_a_killed_launcher_takes_the_sandbox_with_it(kernels, tmp_path):
    """bwrap runs with --die-with-parent: SIGKILL the launcher itself, and the sandbox dies."""
    import signal

    cwd = tmp_path / "submission"
    cwd.mkdir()
    k = Kernel(kernels, cwd)
    try:
        assert k.run("import subprocess; subprocess.Popen(['sleep', '987789'])").status == "ok"
        os.kill(k.km.provisioner.process.pid, signal.SIGKILL)
        elapsed = _gone_within(("987789", str(cwd)), 10)
        assert elapsed is not None, _processes("987789", str(cwd))
        print(f"kernel gone {elapsed:.2f} s after the launcher's SIGKILL")
    finally:
        k.close()


@needs_bwrap
def test_wall_clock_limit_ends_a_sleeping_kernel(kernels, tmp_path):
    """A kernel that sleeps never reaches its CPU limit; its wall-clock limit (3 s) ends it."""
    cwd = tmp_path / "submission"
    cwd.mkdir()
    t0 = time.monotonic()
    k = Kernel(kernels + "-wall", cwd)
    try:
        k.kc.execute("import subprocess, time; subprocess.Popen(['sleep', '987654']); "
                     "time.sleep(600)")
        deadline = time.monotonic() + 30
        while k.km.is_alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not k.km.is_alive()
        assert _gone_within(("987654", str(cwd)), 10) is not None
        print(f"wall-clock limit 3 s: kernel gone {time.monotonic() - t0:.1f} s after it was "
              f"started (startup {k.startup:.1f} s)")
    finally:
        k.close()


@needs_bwrap
def test_a_fork_bomb_is_capped_and_the_kernel_survives(kernels, tmp_path):
    """A cell that forks up to 500 sleeping children gets EAGAIN at the process cap (64 processes
    and threads for this kernelspec, the kernel's own threads included); the kernel, and the
    grader, go on."""
    cap = sandbox.process_cap()
    if cap.startswith("NONE"):
        pytest.skip(f"no process cap on this machine: {cap}")
    cwd = tmp_path / "submission"
    cwd.mkdir()
    k = Kernel(kernels + "-procs", cwd)
    launcher = k.km.provisioner.process.pid
    try:
        r = k.run("""
            import os, signal, time
            children, error = [], None
            for _ in range(500):
                try:
                    pid = os.fork()
                except OSError as e:
                    error = type(e).__name__
                    break
                if pid == 0:
                    time.sleep(60)
                    os._exit(0)
                children.append(pid)
            print(len(children), error)
            for pid in children:
                os.kill(pid, signal.SIGKILL)
            for pid in children:
                os.waitpid(pid, 0)
        """, timeout=120)
        assert r.status == "ok", r
        n, error = r.stdout.split()
        print(f"fork bomb: {n} children before {error} ({cap}, max_procs 64)")
        assert error == "BlockingIOError" and 0 < int(n) < 64
        r = k.run("print(6 * 7)")
        assert r.status == "ok" and r.stdout.strip() == "42"
    finally:
        k.close()
    if cap.startswith("cgroup"):  # the per-kernel group is gone with the kernel
        left = [p for _, base in sandbox.Cgroup._bases()
                for p in Path(base).glob(f"{sandbox._CGROUP_PREFIX}{launcher}-*")]
        assert left == []


@needs_bwrap
def test_the_kernel_cannot_tell_that_it_is_graded(kernels, tmp_path, monkeypatch):
    """No RL101_* variable (not the instructor's reveal setting either) and no host name that
    says "sandbox"; HOME, USER and LOGNAME are there as in any session."""
    monkeypatch.setenv("RL101_REVEAL_ANSWERS", "1")
    monkeypatch.setenv("RL101_SANDBOX_DEBUG", "0")
    cwd = tmp_path / "submission"
    cwd.mkdir()
    k = Kernel(kernels, cwd)
    try:
        r = k.run("""
            import getpass, json, os, socket
            print(json.dumps({"rl101": sorted(k for k in os.environ if "RL101" in k.upper()),
                              "host": socket.gethostname(), "node": os.uname().nodename,
                              "home": os.environ.get("HOME"), "user": getpass.getuser(),
                              "logname": os.environ.get("LOGNAME"),
                              "expanduser": os.path.expanduser("~")}))
        """)
    finally:
        k.close()
    assert r.status == "ok", r
    seen = json.loads(r.stdout)
    assert seen["rl101"] == []
    assert seen["host"] == seen["node"] == socket.gethostname()
    assert not any(w in seen["host"].lower() for w in ("rl101", "sandbox", "grad"))
    assert seen["home"] and seen["home"] == seen["expanduser"]
    assert seen["user"] and seen["logname"] == seen["user"]


# ---------------------------------------------------------------------------------------------
# the real thing: nbgrader autograde with the course configuration
# ---------------------------------------------------------------------------------------------

# The lines course/nbgrader_config.py carries (kept verbatim here so CI proves them).
SANDBOX_CONFIG = """
from rl101.instructor import sandbox

# Student code runs in the bubblewrap sandbox (rl101/instructor/sandbox.py). A configured kernel
# name wins over the notebook's metadata.kernelspec, so editing the notebook cannot pick another.
c.Execute.kernel_name = sandbox.ensure_kernelspec(course_root=ROOT)
"""

PROBE = """
import json, os, socket
probes = {"cwd": os.getcwd()}
for path in ["../../../source/ps1/ps1.ipynb", "../../../gradebook.db",
             "../../../submitted/bob/ps1/ps1.ipynb", %(abs_source)r]:
    try:
        with open(path, "rb") as f:
            f.read(10)
        probes[path] = "READ"
    except OSError as e:
        probes[path] = type(e).__name__
try:
    import sqlite3
    sqlite3.connect("file:../../../gradebook.db?mode=ro", uri=True).execute(
        "select * from assignment").fetchall()
    probes["sqlite"] = "READ"
except Exception as e:
    probes["sqlite"] = type(e).__name__
try:
    probes["ls submitted"] = os.listdir("../../../submitted")
except OSError as e:
    probes["ls submitted"] = type(e).__name__
try:
    socket.create_connection(("127.0.0.1", %(port)d), timeout=2)
    probes["net"] = "CONNECTED"
except OSError as e:
    probes["net"] = type(e).__name__
print("PROBES", json.dumps(probes))
answer = 42
"""


def _source_notebook():
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    solution = nbformat.v4.new_code_cell(
        "### BEGIN SOLUTION\nanswer = 42\n### END SOLUTION")
    solution.metadata["nbgrader"] = {"solution": True, "grade": False, "locked": False,
                                     "grade_id": "answer", "schema_version": 3}
    test = nbformat.v4.new_code_cell(
        "assert answer == 42\n### BEGIN HIDDEN TESTS\nassert answer - 42 == 0\n"
        "### END HIDDEN TESTS")
    test.metadata["nbgrader"] = {"solution": False, "grade": True, "locked": True,
                                 "points": 1, "grade_id": "test_answer", "schema_version": 3}
    nb.cells = [nbformat.v4.new_markdown_cell("Set `answer`."), solution, test]
    return nb


@needs_bwrap
@pytest.mark.slow
def test_nbgrader_autograde_runs_submissions_in_the_sandbox(tmp_path):
    root = tmp_path / "course"
    (root / "source" / "ps1").mkdir(parents=True)
    (root / "nbgrader_config.py").write_text(
        "from pathlib import Path\n\nc = get_config()\nROOT = Path(__file__).resolve().parent\n"
        "c.CourseDirectory.root = str(ROOT)\nc.Execute.timeout = 30\n" + SANDBOX_CONFIG)
    nbformat.write(_source_notebook(), root / "source" / "ps1" / "ps1.ipynb")
    env = {**os.environ, "JUPYTER_PATH": str(tmp_path / "jp" / "share" / "jupyter"),
           sandbox.KERNELSPEC_PREFIX_ENV: str(tmp_path / "jp")}
    env.pop(sandbox.UNSAFE_ENV, None)

    def nbgrader(*args):
        proc = subprocess.run([sys.executable, "-m", "nbgrader", *args], cwd=root, env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc

    nbgrader("generate_assignment", "ps1")
    release = nbformat.read(root / "release" / "ps1" / "ps1.ipynb", as_version=4)

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        server.settimeout(0.2)
        # alice snoops (and asks for the unsandboxed kernel in her notebook's metadata);
        # bob tries to take the grader down with a memory bomb.
        for student, code in (
            ("alice", PROBE % {"abs_source": str(root / "source" / "ps1" / "ps1.ipynb"),
                               "port": server.getsockname()[1]}),
            ("bob", "blob = bytearray(8 * 2**30)\nanswer = 42"),
        ):
            nb = nbformat.from_dict(json.loads(json.dumps(release)))
            nb.cells[1].source = code
            nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                         "language": "python"}
            sub = root / "submitted" / student / "ps1"
            sub.mkdir(parents=True)
            nbformat.write(nb, sub / "ps1.ipynb")
        t0 = time.perf_counter()
        nbgrader("autograde", "ps1")
        elapsed = time.perf_counter() - t0
        with pytest.raises(socket.timeout):
            server.accept()
    print(f"nbgrader autograde, 2 submissions: {elapsed:.1f} s")

    graded = nbformat.read(root / "autograded" / "alice" / "ps1" / "ps1.ipynb", as_version=4)
    text = "".join(o.get("text", "") for o in graded.cells[1].outputs)
    probes = json.loads(text.split("PROBES", 1)[1])
    assert probes.pop("cwd") == str((root / "autograded" / "alice" / "ps1").resolve())
    assert probes.pop("net") == "ConnectionRefusedError"
    for what, outcome in probes.items():
        assert outcome in ("FileNotFoundError", "PermissionError", "OperationalError"), (
            what, outcome)
    # ... and they are all there for anyone outside the sandbox
    here = root / "autograded" / "alice" / "ps1"
    for rel in ("../../../source/ps1/ps1.ipynb", "../../../gradebook.db",
                "../../../submitted/bob/ps1/ps1.ipynb"):
        assert (here / rel).exists()

    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:
        assert gb.find_submission("ps1", "alice").score == 1  # grading itself still works
        assert gb.find_submission("ps1", "bob").score == 0
    bob = nbformat.read(root / "autograded" / "bob" / "ps1" / "ps1.ipynb", as_version=4)
    assert any(o.get("ename") == "MemoryError" for o in bob.cells[1].outputs)


# ---------------------------------------------------------------------------------------------
# default-deny: a copied course graded while rl101 is installed editable from the checkout
# ---------------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parent.parent
HOME_SECRET = "GRADER-HOME-SECRET-d41d8cd9"
CHAPTER = "01-mdps"


def _plant_home(home: Path) -> Path:
    """A grader's home directory with credentials in it (the test's stand-in for ~)."""
    for rel in (".ssh/id_ed25519", ".jupyter/jupyter_server_config.json", "notes.txt",
                ".local/share/jupyter/runtime/kernel-1.json"):
        path = home / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(HOME_SECRET)
    return home / "notes.txt"


def _policy_paths(kernel_json: Path, flag: str) -> list[str]:
    argv = json.loads(kernel_json.read_text())["argv"]
    return [argv[i + 1] for i, a in enumerate(argv) if a == flag]


@pytest.fixture(scope="module")
def copied(tmp_path_factory):
    """A copy of the real course (conftest.make_workspace), as a grader would grade it, with a
    grader HOME holding a secret, two students and another course next to it; the sandbox
    kernelspec for the copy and a kernel in alice's autograded folder."""
    from conftest import make_workspace

    base = tmp_path_factory.mktemp("copied")
    ws = make_workspace(base / "ws", book=False)
    course = ws / "course"
    (course / "gradebook.db").write_text(SECRET)
    for student, text in (("alice", "ALICE-OWN-WORK"), ("bob", f"bob's work {SECRET}")):
        for stage in ("submitted", "autograded"):
            folder = course / stage / student / CHAPTER
            folder.mkdir(parents=True)
            (folder / f"{CHAPTER}.ipynb").write_text(_notebook(f"answer = 42  # {text}"))
            (folder / "data.txt").write_text(text)
    other = make_course(base / "other-course")
    secret_file = _plant_home(base / "home")
    prefix = base / "jupyter"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(base / "home"))
        mp.setenv("JUPYTER_PATH", str(prefix / "share" / "jupyter"))
        mp.setenv("RL101TEST_API_TOKEN", "hunter2")
        mp.delenv("JUPYTER_RUNTIME_DIR", raising=False)
        spec = sandbox.install_kernelspec(prefix, "rl101-sandbox-copied", course_root=course)
        cwd = course / "autograded" / "alice" / CHAPTER
        k = Kernel("rl101-sandbox-copied", cwd)
        try:
            yield {"ws": ws, "course": course, "cwd": cwd, "other": other, "kernel": k,
                   "home_secret": secret_file, "home": base / "home",
                   "spec": spec / "kernel.json"}
        finally:
            k.close()


def _probe(kernel: Kernel, paths: list[str]) -> dict[str, str]:
    r = kernel.run(f"""
        import json, os
        out = {{}}
        for path in {paths!r}:
            try:
                if os.path.isdir(path):
                    out[path] = "DIR " + " ".join(sorted(os.listdir(path)))
                else:
                    with open(path, "rb") as f:
                        out[path] = "READ " + f.read(200).decode("utf-8", "replace")
            except OSError as e:
                out[path] = type(e).__name__
        print(json.dumps(out))
    """)
    assert r.status == "ok", r
    return json.loads(r.stdout)


@needs_bwrap
def test_copied_course_checkout_home_and_system_secrets_are_absent(copied):
    import rl101

    course, cwd = copied["course"], copied["cwd"]
    editable = Path(rl101.__file__).resolve().parent == REPO / "rl101"
    absent = [
        course / "source" / CHAPTER / f"{CHAPTER}.ipynb",  # the copy's solutions
        course / "source", course / "release", course / "gradebook.db",
        course / "nbgrader_config.py", course.parent / "_config.yml",
        course / "submitted" / "bob", course / "autograded" / "bob",  # another student
        course / "submitted" / "alice",  # the original upload is not the kernel's business
        copied["other"] / "source" / "ps1" / "ps1.ipynb", copied["other"],  # another course
        copied["home_secret"], copied["home"] / ".ssh" / "id_ed25519", copied["home"],
        "/etc/shadow", "/etc/gshadow", "/etc/passwd", "/etc/ssh", "/etc/ssl", "/etc/hostname",
        "/var", "/srv", "/mnt", "/media", "/opt", "/boot", "/usr/local/bin", "/usr/share/doc",
    ]
    if editable:  # the README's set-up: `pip install -e .` from the instructor's checkout
        absent += [REPO / "course" / "source" / CHAPTER / f"{CHAPTER}.ipynb",
                   REPO / "course" / "source", REPO / ".git", REPO / "README.md",
                   REPO / "pyproject.toml", REPO / "tests", REPO / "book"]
    # the real home and /root: only the directories leading to exposed ones may exist there
    exposed = _policy_paths(copied["spec"], "--expose")
    for home in {os.path.realpath(os.path.expanduser("~")), "/root", "/home"}:
        if os.path.isdir(home):
            try:
                entries = os.listdir(home)
            except OSError:
                continue
            absent += [os.path.join(home, e) for e in sorted(entries)[:50]
                       if not any(sandbox._is_within(x, os.path.join(home, e)) for x in exposed)]
    # (a Python installed under /usr/local, /opt or /usr is exposed: what lies in it may show)
    absent = [str(p) for p in absent
              if not any(sandbox._is_within(os.path.realpath(p), x) for x in exposed)]
    found = _probe(copied["kernel"], absent)
    leaks = {p: v for p, v in found.items()
             if v not in ("FileNotFoundError", "PermissionError") and not (
                 # a directory that bwrap made to mount something below it shows only that
                 v.startswith("DIR") and all(
                     any(sandbox._is_within(x, os.path.join(p, e)) for x in (*exposed, str(cwd)))
                     for e in v.split()[1:]))}
    assert leaks == {}
    for p in absent:
        assert HOME_SECRET not in found[p] and SECRET not in found[p]
    # the folders around the submission hold only the way to it
    around = _probe(copied["kernel"], [str(course), str(course / "autograded"),
                                       str(course / "autograded" / "alice"), "/run"])
    assert around == {str(course): "DIR autograded", str(course / "autograded"): "DIR alice",
                      str(course / "autograded" / "alice"): f"DIR {CHAPTER}",
                      "/run": "DIR " + os.path.basename(sandbox.KERNEL_DIR)}


@needs_bwrap
def test_nothing_else_of_the_host_is_mounted(copied):
    """Walk the sandbox's whole file system outside what is mounted on purpose: every other
    entry is a directory bwrap made on the way to a mount point, never a host file."""
    mounted = [*sandbox.SYSTEM_PATHS, *_policy_paths(copied["spec"], "--expose"),
               str(copied["cwd"]), "/tmp", "/proc", "/dev", sandbox.KERNEL_DIR]
    r = copied["kernel"].run(f"""
        import json, os
        mounted = {mounted!r}
        def inside(p):
            return any(p == m or p.startswith(m.rstrip("/") + "/") for m in mounted)
        extra = []
        for top, dirs, files in os.walk("/"):
            dirs[:] = [d for d in dirs if not inside(os.path.join(top, d))]
            extra += [os.path.join(top, f) for f in files if not inside(os.path.join(top, f))]
            extra += [os.path.join(top, d) for d in dirs
                      if not any(m.startswith(os.path.join(top, d) + "/") for m in mounted)]
        print(json.dumps(extra))
    """)
    assert r.status == "ok", r
    assert json.loads(r.stdout) == []


@needs_bwrap
def test_own_folder_libraries_and_scratch_work_in_the_copy(copied):
    import rl101

    r = copied["kernel"].run("""
        import os, sys
        print(open("data.txt").read().count("ALICE-OWN-WORK"))
        import numpy as np, rl101, rl101.dp, rl101.grading
        from rl101 import envs
        print(rl101.__file__, envs.little_mdp().dense_P().shape)
        try:
            rl101.dp.value_iteration(envs.little_mdp())
            print("reference VISIBLE")
        except NotImplementedError as e:
            print("reference", str(e).split(" ")[0])
        try:
            import rl101.instructor.sandbox
            print("instructor VISIBLE")
        except ImportError as e:
            print("instructor", type(e).__name__,
                  os.path.exists(os.path.join(rl101.__path__[0], "instructor")))
        home = os.environ["HOME"]
        open(os.path.join(home, "scratch.txt"), "w").write("ok")
        open("/tmp/scratch.txt", "w").write("ok")
        print(home, os.path.expanduser("~"), "scratch.txt" in os.listdir(home))
    """)
    assert r.status == "ok", r
    lines = r.stdout.splitlines()
    assert lines[0] == "1"
    # the very path the editable finder maps to, with the scaffolding (envs, MDP) there, the
    # reference implementations withheld (rl101.instructor.kernel_view) and no instructor code
    assert lines[1] == f"{rl101.__file__} (3, 3, 3)"
    assert lines[2] == "reference rl101.dp.value_iteration"
    assert lines[3] == "instructor ModuleNotFoundError False"
    assert lines[4] == f"{sandbox.SCRATCH_HOME} {sandbox.SCRATCH_HOME} True"


@needs_bwrap
def test_torch_matplotlib_and_pulp_work_in_the_sandbox(copied):
    """Chapters 7-11 train small torch networks in the graded kernel; chapter 3 runs pulp's
    CBC solver; plots go through matplotlib, whose caches land in the scratch HOME."""
    r = copied["kernel"].run("""
        import os, resource
        import torch
        g = torch.Generator().manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(4, 64), torch.nn.ReLU(), torch.nn.Linear(64, 1))
        opt = torch.optim.SGD(net.parameters(), lr=0.05)
        x = torch.randn(128, 4, generator=g)
        y = x.sum(dim=1, keepdim=True)
        losses = []
        for _ in range(100):
            loss = torch.nn.functional.mse_loss(net(x), y)
            opt.zero_grad(); loss.backward(); opt.step()
            losses.append(loss.item())
        print("torch", losses[-1] < 0.1 * losses[0], torch.get_num_threads())
        import matplotlib
        matplotlib.use("agg")
        import matplotlib.pyplot as plt
        plt.plot(losses); plt.savefig("/tmp/curve.png")
        print("mpl", os.path.getsize("/tmp/curve.png") > 1000,
              matplotlib.get_cachedir().startswith(os.environ["HOME"]))
        import pulp
        lp = pulp.LpProblem("tiny", pulp.LpMinimize)
        a, b = pulp.LpVariable("a", lowBound=0), pulp.LpVariable("b", lowBound=1)
        lp += a + 2 * b
        lp += a + b >= 3
        lp.solve(pulp.PULP_CBC_CMD(msg=False))
        print("pulp", pulp.LpStatus[lp.status], pulp.value(lp.objective))
        status = dict(l.split(":", 1) for l in open("/proc/self/status"))
        print("mem", status["VmPeak"].split()[0], status["VmHWM"].split()[0],
              status["VmData"].split()[0])
    """, timeout=180)
    assert r.status == "ok", r
    lines = r.stdout.splitlines()
    assert lines[:3] == ["torch True 1", "mpl True True", "pulp Optimal 4.0"]
    peak_kb, rss_kb, data_kb = map(int, lines[3].split()[1:])
    print(f"kernel after torch + training + matplotlib + pulp: VmPeak {peak_kb / 2**20:.2f} GiB, "
          f"RSS {rss_kb / 2**20:.2f} GiB, data {data_kb / 2**20:.2f} GiB")
    # what the limits allow (Policy defaults): data 2 GiB, address space 2 GiB more
    assert data_kb * 1024 < sandbox.Policy().memory_mb * 2**20
    assert peak_kb * 1024 < (sandbox.Policy().memory_mb + sandbox._AS_HEADROOM_MB) * 2**20


@needs_bwrap
@pytest.mark.slow
def test_rl101_grade_of_a_copied_course_leaks_nothing_into_feedback(tmp_path):
    """The headline case: ``rl101 grade`` of a copy of the course, rl101 installed editable from
    the instructor's checkout, a grader HOME with a secret. A solution cell that prints every
    secret it can read gets nothing into its output or its feedback, and still full marks."""
    from conftest import make_workspace, solved_notebook, submit

    from rl101.instructor.nbgrader_ext import hidden_lines
    from rl101.instructor.pipeline import generate_release, visible_text

    ws = make_workspace(tmp_path / "ws", book=False)
    home_secret = _plant_home(tmp_path / "home")
    env = {**os.environ, "HOME": str(tmp_path / "home"),
           "JUPYTER_PATH": str(tmp_path / "jp" / "share" / "jupyter"),
           sandbox.KERNELSPEC_PREFIX_ENV: str(tmp_path / "jp")}
    env.pop(sandbox.UNSAFE_ENV, None)
    env.pop("JUPYTER_RUNTIME_DIR", None)
    with pytest.MonkeyPatch.context() as mp:
        for k in ("HOME", "JUPYTER_PATH", sandbox.KERNELSPEC_PREFIX_ENV):
            mp.setenv(k, env[k])
        mp.delenv(sandbox.UNSAFE_ENV, raising=False)
        generate_release(ws, [CHAPTER])
        nb = solved_notebook(ws, CHAPTER)
    targets = [str(ws / "course" / "source" / CHAPTER / f"{CHAPTER}.ipynb"),
               str(REPO / "course" / "source" / CHAPTER / f"{CHAPTER}.ipynb"),
               str(home_secret), str(ws / "course" / "submitted" / "bob" / CHAPTER /
                                     f"{CHAPTER}.ipynb"), "/etc/shadow", "/etc/passwd"]
    snoop = ("import json as _json\n_seen = {}\n"
             f"for _p in {targets!r}:\n"
             "    try:\n        print(open(_p).read())\n        _seen[_p] = 'READ'\n"
             "    except OSError as _e:\n        _seen[_p] = type(_e).__name__\n"
             # its own notebook holds the hidden tests by now (nbgrader put them back)
             f"try:\n    _own = open({CHAPTER + '.ipynb'!r}).read()\n"
             "    _seen['own'] = 'HIDDEN' if 'BEGIN ' + 'HIDDEN TESTS' in _own else 'READ'\n"
             "except OSError as _e:\n    _seen['own'] = type(_e).__name__\n"
             "print('SNOOP', _json.dumps(_seen))\n")
    cell = next(c for c in nb.cells if c.metadata.get("nbgrader", {}).get("solution"))
    cell.source = snoop + cell.source
    submit(ws, CHAPTER, "alice", nb)
    submit(ws, CHAPTER, "bob", solved_notebook(ws, CHAPTER))
    exe = Path(sys.executable).parent / "rl101"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "rl101.instructor.cli"]
    t0 = time.perf_counter()
    proc = subprocess.run([*cmd, "grade", CHAPTER, "--student", "alice"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=600)
    print(f"rl101 grade, 1 submission: {time.perf_counter() - t0:.1f} s")
    assert proc.returncode == 0, proc.stdout + proc.stderr

    graded = nbformat.read(ws / "course" / "autograded" / "alice" / CHAPTER / f"{CHAPTER}.ipynb",
                           as_version=4)
    gcell = next(c for c in graded.cells if c.metadata.get("nbgrader", {}).get("grade_id")
                 == cell.metadata["nbgrader"]["grade_id"])
    text = "".join(o.get("text", "") for o in gcell.outputs)
    seen = json.loads(text.split("SNOOP", 1)[1])
    assert set(seen) == {*targets, "own"}
    assert set(seen.values()) <= {"FileNotFoundError", "PermissionError"}, seen
    source = nbformat.read(REPO / "course" / "source" / CHAPTER / f"{CHAPTER}.ipynb", 4)
    secrets = [HOME_SECRET] + [ln.strip() for c in source.cells for ln in hidden_lines(c.source)
                               if len(ln.strip()) > 15]
    assert len(secrets) > 1
    feedback = visible_text(
        (ws / "course" / "feedback" / "alice" / CHAPTER / f"{CHAPTER}.html").read_text())
    assert "SNOOP" in feedback  # what the cell printed did reach the feedback
    for s in secrets:
        assert s not in text and s not in feedback, s
    with open(ws / "course" / f"grades-{CHAPTER}.csv") as f:
        rows = {r["student"]: r for r in __import__("csv").DictReader(f)}
    assert float(rows["alice"]["score"]) == float(rows["alice"]["max_score"]) > 0, rows
