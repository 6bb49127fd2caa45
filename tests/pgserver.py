"""A throw-away PostgreSQL server for the tests (Debian's ``postgresql`` package).

:func:`postgres_server` runs ``initdb`` on a fresh temporary data directory, starts ``postgres``
on a free port of 127.0.0.1 (and a unix socket inside the data directory), and stops it and
removes everything at the end. PostgreSQL refuses to run as root: as root, the binaries run as
the unprivileged ``postgres`` user (``runuser``) on a directory that user owns; as anyone else,
as that user. Authentication is ``trust``, on loopback only.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path


def pg_bindir() -> Path | None:
    """The directory of ``initdb``/``pg_ctl``: on PATH, else Debian's newest version."""
    found = shutil.which("pg_ctl")
    if found and shutil.which("initdb"):
        return Path(found).parent
    dirs = sorted(glob.glob("/usr/lib/postgresql/*/bin"),
                  key=lambda d: int(Path(d).parent.name) if Path(d).parent.name.isdigit() else 0)
    for d in reversed(dirs):
        if (Path(d) / "initdb").exists() and (Path(d) / "pg_ctl").exists():
            return Path(d)
    return None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    def __init__(self, bindir: Path, base: Path, port: int, user: str, runner: list[str]):
        self.bindir, self.base, self.port, self.user, self.runner = bindir, base, port, user, runner
        self.data = base / "data"

    def url(self, dbname: str = "postgres") -> str:
        """SQLAlchemy URL of database ``dbname`` (psycopg 3 driver)."""
        return f"postgresql+psycopg://{self.user}@127.0.0.1:{self.port}/{dbname}"

    def create_database(self, dbname: str) -> str:
        """Create ``dbname`` (dropping an older one) and return its URL."""
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.port, user=self.user,
                             dbname="postgres", autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{dbname}" WITH (FORCE)')
            conn.execute(f'CREATE DATABASE "{dbname}"')
        return self.url(dbname)

    def _run(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run([*self.runner, *args], capture_output=True, text=True,
                              timeout=timeout, cwd=self.base)

    def start(self) -> None:
        proc = self._run(str(self.bindir / "initdb"), "-D", str(self.data), "-U", self.user,
                         "--auth=trust", "--no-sync", "-E", "UTF8", "--locale=C")
        if proc.returncode != 0:
            raise RuntimeError(f"initdb failed:\n{proc.stdout}\n{proc.stderr}")
        opts = (f"-c listen_addresses=127.0.0.1 -c port={self.port} "
                f"-c unix_socket_directories={self.data} -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c max_connections=100")
        proc = self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-l",
                         str(self.base / "server.log"), "-o", opts, "-w", "-t", "90", "start")
        if proc.returncode != 0:
            log = (self.base / "server.log")
            raise RuntimeError(f"pg_ctl start failed:\n{proc.stdout}\n{proc.stderr}\n"
                               + (log.read_text()[-2000:] if log.exists() else ""))
        deadline = time.monotonic() + 30
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "immediate",
                      "-w", "stop", timeout=60)
        shutil.rmtree(self.base, ignore_errors=True)


@contextlib.contextmanager
def postgres_server():
    """A running throw-away server (see the module's doc); raises if it cannot start."""
    bindir = pg_bindir()
    if bindir is None:
        raise FileNotFoundError("PostgreSQL binaries (initdb, pg_ctl) not found; "
                                "apt-get install postgresql")
    base = Path(tempfile.mkdtemp(prefix="rl101-pg-"))
    if os.geteuid() == 0:
        runner, user = ["runuser", "-u", "postgres", "--"], "postgres"
        pw = pwd.getpwnam("postgres")
        os.chown(base, pw.pw_uid, pw.pw_gid)
    else:
        runner, user = [], pwd.getpwuid(os.geteuid()).pw_name
    server = PostgresServer(bindir, base, free_port(), user, runner)
    try:
        server.start()
        yield server
    finally:
        server.stop()
