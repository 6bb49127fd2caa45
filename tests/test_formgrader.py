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
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import browser as devtools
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
    """One headless Chromium tab over the DevTools protocol (tests/browser.py)."""
    if devtools.chromium() is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does)")
    tab = devtools.Browser(tmp_path / "profile")
    try:
        tab.send("Emulation.setDeviceMetricsOverride", width=1280, height=2000,
                 deviceScaleFactor=1, mobile=False)
        yield tab
    finally:
        tab.close()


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
    browser.send("Page.navigate", url=page)
    # the page renders the autograded notebook with one score input per graded cell
    ids = json.loads(browser.wait_for(
        "(() => { if (document.readyState !== 'complete') return ''; "
        "const s = [...document.querySelectorAll('input.score')];"
        " return s.length && JSON.stringify(s.map(e => e.id)); })()"))
    assert sorted(ids) == sorted(auto)
    shot = browser.send("Page.captureScreenshot", format="png")["data"]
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
