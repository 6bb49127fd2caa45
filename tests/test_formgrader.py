"""The formgrader, end to end, against a PostgreSQL gradebook (issue 11).

A course graded into PostgreSQL (``rl101 grade`` on a local Dask cluster for two students, plain
``nbgrader autograde`` for a third), JupyterLab with nbgrader's server extension on 127.0.0.1,
and headless Chromium driven over the DevTools protocol (websocket, no downloaded browser): the
formgrader page of an autograded submission renders with a score input per graded cell; its
scores, and a manual grade saved through the formgrader API that the page uses, are checked in
the gradebook and in ``nbgrader export``'s CSV.
"""

from __future__ import annotations

import base64
import csv
import json
import os
import secrets
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from conftest import make_workspace
from pgserver import free_port
from test_cluster import ASSIGNMENT, _populate

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("cluster")]


def _wait_http(url: str, timeout: float) -> bytes:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                return r.read()
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


class DevTools:
    """The smallest Chrome DevTools Protocol client: one page, request/response."""

    def __init__(self, ws_url: str):
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=120, suppress_origin=True)
        self.n = 0

    def call(self, method: str, **params):
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.n:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def eval(self, expression: str):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 90):
        deadline = time.monotonic() + timeout
        while True:
            value = self.eval(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"never true in the page: {expression}")
            time.sleep(0.5)


@pytest.fixture(scope="module")
def graded_pg(tmp_path_factory, postgres):
    from rl101.instructor.grader import grade
    from rl101.instructor.pipeline import generate_release, nbgrader

    url = postgres.create_database("formgrader")
    root = make_workspace(tmp_path_factory.mktemp("formgrader"), book=False)
    old = os.environ.get("RL101_DB_URL")
    os.environ["RL101_DB_URL"] = url
    try:
        generate_release(root, [ASSIGNMENT])
        _populate(root, ["sol1", "wrong", "sol2"])
        grade(ASSIGNMENT, root=root, workers=1, students=["sol1", "wrong"], progress=False)
        # the plain nbgrader command, same config, same PostgreSQL gradebook
        nbgrader(root, "autograde", ASSIGNMENT, "--student", "sol2", "--force",
                 "--log-level=WARN", env=dict(os.environ))
    finally:
        if old is None:
            os.environ.pop("RL101_DB_URL")
        else:
            os.environ["RL101_DB_URL"] = old
    return root, url


@pytest.fixture(scope="module")
def formgrader(graded_pg, tmp_path_factory):
    root, url = graded_pg
    port, token = free_port(), secrets.token_hex(16)
    log = tmp_path_factory.mktemp("jupyter") / "server.log"
    env = {**os.environ, "RL101_DB_URL": url}
    jupyter = Path(sys.executable).parent / "jupyter"
    with log.open("w") as fh:
        proc = subprocess.Popen(
            [str(jupyter), "lab", "--no-browser", "--allow-root", "--ServerApp.ip=127.0.0.1",
             f"--ServerApp.port={port}", f"--IdentityProvider.token={token}",
             f"--ServerApp.root_dir={root / 'course'}", "--ServerApp.port_retries=0"],
            cwd=root / "course", env=env, stdout=fh, stderr=subprocess.STDOUT,
            start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        _wait_http(f"{base}/api/status?token={token}", 180)
        yield {"base": base, "token": token, "root": root, "url": url}
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@pytest.fixture
def browser(tmp_path):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does)")
    profile = tmp_path / "profile"
    proc = subprocess.Popen(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
         f"--user-data-dir={profile}", "--window-size=1280,2000", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        active = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (active.exists() and active.read_text().strip()):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.2)
        port = int(active.read_text().split()[0])
        targets = json.loads(_wait_http(f"http://127.0.0.1:{port}/json/list", 30))
        page = next(t for t in targets if t.get("type") == "page")
        tools = DevTools(page["webSocketDebuggerUrl"])
        tools.call("Page.enable")
        tools.call("Runtime.enable")
        yield tools
        tools.ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_formgrader_shows_scores_and_saves_a_manual_grade(formgrader, browser, artifacts):
    from nbgrader.api import Gradebook

    from rl101.instructor.pipeline import nbgrader

    root, url = formgrader["root"], formgrader["url"]
    with Gradebook(url) as gb:
        nb = gb.find_submission_notebook(ASSIGNMENT, ASSIGNMENT, "wrong")
        sub_id = nb.id
        auto = {g.name: (g.auto_score, g.max_score, g.id) for g in nb.grades}
        total_before = float(nb.score)
        plain = gb.find_submission(ASSIGNMENT, "sol2")
        assert plain.score == plain.max_score > 0, "plain nbgrader autograde into PostgreSQL"
    lost = sorted(n for n, (a, m, _) in auto.items() if a < m)
    assert lost, auto

    base, token = formgrader["base"], formgrader["token"]
    page = f"{base}/formgrader/submissions/{sub_id}/?token={token}"
    browser.call("Page.navigate", url=page)
    # the page renders the autograded notebook with one score input per graded cell
    ids = json.loads(browser.wait_for(
        "(() => { if (document.readyState !== 'complete') return ''; "
        "const s = [...document.querySelectorAll('input.score')];"
        " return s.length && JSON.stringify(s.map(e => e.id)); })()"))
    assert sorted(ids) == sorted(auto)
    shot = browser.call("Page.captureScreenshot", format="png")["data"]
    (artifacts / "formgrader-submission.png").write_bytes(base64.b64decode(shot))
    # The page's script fills those inputs from the formgrader API only after MathJax has
    # loaded, from a CDN, which this offline machine cannot reach; so the scores and the
    # manual grade go through that same API (what the page's JavaScript calls).
    auth = {"Authorization": f"token {token}"}
    req = urllib.request.Request(f"{base}/formgrader/api/grades?submission_id={sub_id}",
                                 headers=auth)
    with urllib.request.urlopen(req, timeout=60) as r:
        api = {g["name"]: g for g in json.load(r)}
    assert {n: g["auto_score"] for n, g in api.items()} == {n: a for n, (a, _, _) in auto.items()}

    # the instructor gives full credit on the first exercise the autograder failed
    name = lost[0]
    max_score = auto[name][1]
    body = json.dumps({"manual_score": max_score, "extra_credit": None}).encode()
    req = urllib.request.Request(f"{base}/formgrader/api/grade/{api[name]['id']}", data=body,
                                 method="PUT", headers={**auth, "Content-Type":
                                                        "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        assert json.load(r)["manual_score"] == max_score
    deadline = time.monotonic() + 60
    while True:
        with Gradebook(url) as gb:
            saved = {g.name: g.manual_score for g in
                     gb.find_submission_notebook(ASSIGNMENT, ASSIGNMENT, "wrong").grades}
            total = float(gb.find_submission(ASSIGNMENT, "wrong").score)
        if any(v is not None for v in saved.values()) or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    changed = {n: v for n, v in saved.items() if v is not None}
    assert len(changed) == 1, saved
    (cell, manual), = changed.items()
    assert manual == max_score
    assert total == pytest.approx(total_before - auto[cell][0] + max_score)

    # the plain export sees it
    out = root / "course" / "export.csv"
    nbgrader(root, "export", "--to", str(out), "--log-level=WARN",
             env={**os.environ, "RL101_DB_URL": url})
    rows = {r["student_id"]: r for r in csv.DictReader(out.open())}
    assert float(rows["wrong"]["score"]) == pytest.approx(total)
    assert float(rows["sol1"]["score"]) == float(rows["sol1"]["max_score"])
