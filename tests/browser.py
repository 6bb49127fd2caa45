"""The website as a student meets it: every page walked in one headless Chromium, driven over
the DevTools protocol (no browser download: the system's chromium; websocket-client).

For each page and each width (1280 px, and 390 px as a phone) :func:`walk_site` records what
:data:`PAGE_PROBE` measures after MathJax has typeset: the links and buttons, unrendered TeX,
horizontal page scroll and cut-off content, figure links, the bytes the first visit loaded,
and axe-core's accessibility violations (axe-core vendored in tests/vendor/axe-core, MPL-2.0).
:func:`check_links` resolves the links against the built site and the student bundle.

As a script it prints the numbers for a built site (the issue's before/after table):

    python tests/browser.py _build/html [BUNDLE_DIR]
"""

from __future__ import annotations

import base64
import functools
import http.server
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from urllib.parse import unquote, urlsplit

AXE = Path(__file__).resolve().parent / "vendor" / "axe-core" / "axe.min.js"
WIDTHS = {1280: 800, 390: 844}
STUDENT_REPO = "rl101-course/rl101-student"


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """One headless Chromium and one tab, over the DevTools protocol (synchronous)."""

    def __init__(self, profile: Path, *, hide_scrollbars: bool = False):
        import websocket  # websocket-client

        exe = chromium()
        if exe is None:
            raise RuntimeError("chromium is not installed")
        profile.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", *(["--hide-scrollbars"] if hide_scrollbars else []),
             "--remote-debugging-port=0",
             "--remote-allow-origins=*", f"--user-data-dir={profile}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = profile / "DevToolsActivePort"
        for _ in range(300):
            if port_file.exists() and port_file.read_text().strip():
                break
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        tabs = []
        for _ in range(100):
            try:
                tabs = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                                         timeout=5).read())
            except OSError:
                tabs = []
            tabs = [t for t in tabs if t.get("type") == "page"]
            if tabs:
                break
            time.sleep(0.1)
        self.ws = websocket.create_connection(tabs[0]["webSocketDebuggerUrl"], timeout=120,
                                              suppress_origin=True)
        self._id = 0
        self.events: list[str] = []
        self.send("Page.enable")
        self.send("Network.enable")
        self.send("Network.setCacheDisabled", cacheDisabled=True)  # every visit a first one

    def send(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg["method"])

    def wait_event(self, name: str, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while name not in self.events:
            self.ws.settimeout(max(0.1, deadline - time.monotonic()))
            try:
                msg = json.loads(self.ws.recv())
            except Exception:  # noqa: BLE001 - websocket timeout
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no {name} within {timeout} s") from None
                continue
            finally:
                self.ws.settimeout(120)
            if "method" in msg:
                self.events.append(msg["method"])

    def evaluate(self, expression: str, *, timeout: float = 60):
        res = self.send("Runtime.evaluate", expression=expression, awaitPromise=True,
                        returnByValue=True, timeout=int(timeout * 1000))
        if "exceptionDetails" in res:
            raise RuntimeError(f"page script failed: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 90):
        """The value of ``expression`` once it is truthy (polled every 0.5 s)."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"never true in the page: {expression}")
            time.sleep(0.5)

    def open(self, url: str, width: int, height: int) -> None:
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=width < 600)
        self.events.clear()
        self.send("Page.navigate", url=url)
        self.wait_event("Page.loadEventFired")
        try:
            self.evaluate(READY)
        except RuntimeError as exc:  # the page sent us on (a redirect): wait for that one
            if "navigated" not in str(exc):
                raise
            self.events.clear()
            self.wait_event("Page.loadEventFired")
            self.evaluate(READY)

    def resize(self, width: int, height: int) -> None:
        """The loaded page at another width (the phone's: mobile viewport rules)."""
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=width < 600)
        self.evaluate("new Promise(function (done) { requestAnimationFrame(function () {"
                      " setTimeout(function () { done(true); }, 300); }); })")

    def screenshot(self, path: Path) -> None:
        data = self.send("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


#: resolves once the page has loaded, MathJax (if any) has typeset, and fonts are in
READY = r"""new Promise(function (done) {
  var t0 = Date.now();
  (function wait() {
    if (document.readyState !== "complete" || location.href === "about:blank") {
      return setTimeout(wait, 50);
    }
    var mj = window.MathJax && MathJax.startup && MathJax.startup.promise;
    var mathjax = document.querySelector('script[src*="mathjax"]');
    if (mathjax && !mj && Date.now() - t0 < 20000) { return setTimeout(wait, 50); }
    // MathJax that never finishes (a component missing) must not hang the walk: the
    // probe then finds the raw TeX
    var late = new Promise(function (ok) { setTimeout(ok, 30000); });
    Promise.race([Promise.resolve(mj), late]).then(function () { return document.fonts.ready; })
      .then(function () { setTimeout(function () { done(true); }, 150); });
  })();
})"""

#: measured on a typeset page; returns a JSON-able object
PAGE_PROBE = r"""(function () {
  var vw = window.innerWidth;
  var col = document.querySelector("article.bd-article") || document.querySelector("main");
  var colRight = col ? col.getBoundingClientRect().right : vw;
  function scrolls(el) {
    var o = getComputedStyle(el).overflowX;
    return o === "auto" || o === "scroll";
  }
  function inside(el, sel) { return !!(el.closest && el.closest(sel)); }
  function shown(el) {
    var r = el.getBoundingClientRect();
    var s = getComputedStyle(el);
    return r.width > 0 && r.height > 0 && s.visibility !== "hidden" && s.display !== "none";
  }
  var out = {url: location.href, width: vw, links: [], tex: [], overflow: [], cut: [],
             figures: [], anchors: [], title: document.title};
  // links and buttons: every <a href>, the header's dropdown entries included
  document.querySelectorAll("a[href]").forEach(function (a) {
    var raw = a.getAttribute("href");
    if (!raw || raw.indexOf("javascript:") === 0 || raw.indexOf("mailto:") === 0) { return; }
    var label = (a.getAttribute("aria-label") || a.textContent || a.title || "").trim();
    out.links.push({href: a.href, raw: raw, label: label.slice(0, 60),
                    header: inside(a, ".header-article, .bd-header-article, .dropdown-menu")});
    if (raw.charAt(0) === "#" && raw.length > 1) {
      var id = decodeURIComponent(raw.slice(1));
      if (!document.getElementById(id) && !document.getElementsByName(id).length) {
        out.anchors.push(raw);
      }
    }
  });
  // unrendered TeX in what a reader sees (code, maths and the search box excluded)
  var TEX = new RegExp("\\$[^$\\n]{0,200}[\\\\^_{][^$\\n]{0,200}\\$|\\\\\\(|\\\\\\)|" +
    "\\\\\\[|\\\\\\]|\\\\(?:alpha|beta|gamma|delta|epsilon|theta|lambda|pi|sigma|frac|" +
    "sum|max|min|mathbf|mathcal|hat|left|right|leftarrow|bigl|bigr|cdot|operatorname|" +
    "qquad|quad)\\b");
  if (col) {
    var walker = document.createTreeWalker(col, NodeFilter.SHOW_TEXT, {acceptNode: function (n) {
      var p = n.parentElement;
      if (!p || p.closest("pre, code, kbd, script, style, mjx-container, .highlight, " +
                          "textarea, .MathJax, mjx-assistive-mml")) {
        return NodeFilter.FILTER_REJECT;
      }
      return NodeFilter.FILTER_ACCEPT;
    }});
    var texts = [];
    while (walker.nextNode()) { texts.push(walker.currentNode); }
    // a paragraph's or a list item's whole text: TeX split over several nodes
    var blocks = new Set();
    texts.forEach(function (n) {
      var b = n.parentElement.closest("p, li, td, th, dt, dd, h1, h2, h3, h4, figcaption, " +
                                      ".cell_output, caption") || n.parentElement;
      blocks.add(b);
    });
    blocks.forEach(function (b) {
      var clone = b.cloneNode(true);
      clone.querySelectorAll("pre, code, mjx-container, script, style, .highlight")
        .forEach(function (e) { e.remove(); });
      var t = clone.textContent;
      var m = TEX.exec(t);
      if (m) {
        out.tex.push({tag: b.tagName.toLowerCase(), text: t.slice(Math.max(0, m.index - 40),
                                                           m.index + 60).trim()});
      }
    });
  }
  // the page itself must not scroll sideways
  out.scrollWidth = document.documentElement.scrollWidth;
  // content past the column (or the screen) that no scrolling box of its own holds
  var limit = Math.min(vw, colRight + 1);
  if (col) {
    col.querySelectorAll("*").forEach(function (el) {
      if (!shown(el)) { return; }
      var r = el.getBoundingClientRect();
      if (r.right <= limit + 1) { return; }
      for (var e = el.parentElement; e && e !== document.body; e = e.parentElement) {
        if (scrolls(e) && e.getBoundingClientRect().right <= limit + 1) { return; }
        if (getComputedStyle(e).overflowX === "hidden") { break; }
      }
      if (el.closest("mjx-container, .highlight, pre")) { return; }
      out.overflow.push({tag: el.tagName.toLowerCase(), cls: String(el.className).slice(0, 40),
                         right: Math.round(r.right), limit: Math.round(limit),
                         text: (el.textContent || "").trim().slice(0, 60)});
    });
    // hidden by a scrolling box that is not code or maths: a wide output line, a table
    col.querySelectorAll(".cell_output pre, table, .pst-scrollable-table-container, " +
                         ".cell_output .output").forEach(function (el) {
      if (!shown(el) || el.closest(".cell_input")) { return; }
      // a table may scroll in its own box when its scrollbar is always drawn (styled, as
      // for wide equations); a one-line output must wrap
      var bar = getComputedStyle(el, "::-webkit-scrollbar").height;
      var tableBox = el.tagName !== "PRE" && bar !== "auto" && bar !== "";
      if (el.scrollWidth > el.clientWidth + 2 && scrolls(el) && !tableBox) {
        out.cut.push({tag: el.tagName.toLowerCase(), cls: String(el.className).slice(0, 40),
                      hidden: el.scrollWidth - el.clientWidth,
                      text: (el.textContent || "").trim().slice(0, 80)});
      }
    });
    col.querySelectorAll(".cell_output img").forEach(function (img) {
      var a = img.closest("a[href]");
      out.figures.push({src: img.src, alt: img.getAttribute("alt") || "",
                        link: a ? a.href : null, width: img.naturalWidth,
                        shown: Math.round(img.getBoundingClientRect().width)});
    });
  }
  // display equations: each fits the text column, or a box inside the column scrolls it with
  // a scrollbar that is always drawn (one that takes layout space and is styled with
  // ::-webkit-scrollbar: Chromium and Safari on macOS and phones otherwise draw overlay
  // scrollbars, invisible until one scrolls, and the formula looks cut off)
  out.equations = [];
  var right = col ? col.getBoundingClientRect().right : vw;
  document.querySelectorAll('mjx-container[display="true"]').forEach(function (el) {
    var rect = el.getBoundingClientRect();
    var content = rect.left + el.scrollWidth;
    var scroller = null, wider = false;
    for (var e = el; e && e !== col; e = e.parentElement) {
      if (e.scrollWidth > e.clientWidth + 1) {
        wider = true;
        if (scrolls(e)) { scroller = e; break; }
      }
    }
    var ok, bar = null;
    if (scroller) {
      var s = getComputedStyle(scroller);
      var space = scroller.offsetHeight - scroller.clientHeight
                  - parseFloat(s.borderTopWidth) - parseFloat(s.borderBottomWidth);
      var styled = getComputedStyle(scroller, "::-webkit-scrollbar").height;
      bar = {space: space, styled: styled};
      ok = scroller.getBoundingClientRect().right <= right + 1 && space > 0
           && styled !== "auto" && styled !== "";
    } else {
      ok = !wider && content <= right + 1;
    }
    out.equations.push({ok: ok, content: Math.round(content), column: Math.round(right),
                        scrollbar: bar, tex: (el.textContent || "").slice(0, 60)});
  });
  out.headings = Array.from(document.querySelectorAll("h1, h2, h3, h4")).map(function (h) {
    return h.textContent.replace(/[#\u00b6]\s*$/, "").trim();
  });
  out.search = 0;
  document.querySelectorAll(".search-button, .search-button-field, form.bd-search")
    .forEach(function (el) {
      if (el.offsetParent !== null && shown(el) && !el.closest(".search-button__wrapper")) {
        out.search += 1;
      }
    });
  out.mathjax = document.querySelectorAll("mjx-container").length;
  out.images = Array.from(document.images).map(function (i) { return i.getAttribute("src"); });
  out.rawDisplayMath = (col ? col.innerText : "").indexOf("$$") >= 0;
  // what the first visit loaded (the cache is disabled: every visit is a first one)
  var bytes = 0, byType = {};
  performance.getEntriesByType("navigation").concat(performance.getEntriesByType("resource"))
    .forEach(function (e) {
      var n = e.encodedBodySize || e.transferSize || 0;
      bytes += n;
      var kind = /mathjax/.test(e.name) ? "mathjax" : /fontawesome/.test(e.name) ? "icons" :
                 (e.name.split("?")[0].split(".").pop() || "other");
      byType[kind] = (byType[kind] || 0) + n;
    });
  out.bytes = bytes;
  out.bytesByType = byType;
  return out;
})()"""

#: axe-core at the phone's width: the rules whose outcome the layout can change (every rule
#: runs at 1280 px; the phone's run is the same page, re-laid out: colours, names, headings and
#: landmarks do not change with the width, and a full run costs ~10 s a page)
PHONE_RULES = ["scrollable-region-focusable", "target-size", "meta-viewport",
               "meta-viewport-large", "image-alt", "link-name", "button-name"]
#: the phone rules that run on every page: a page's own content (its wide equations and
#: tables, which scroll in boxes of their own at 390 px) decides them; the others judge the
#: theme's header, sidebar and buttons, the same on every page of one template, and run on
#: the pages of :data:`PHONE_SAMPLE` (target-size alone costs ~5 s a page)
PHONE_RULES_EVERY_PAGE = ["scrollable-region-focusable", "meta-viewport", "meta-viewport-large"]

#: MathJax's glyph boxes are left out (thousands of elements, their text is CSS content; the
#: assistive MathML beside them is what a screen reader reads)
AXE_RUN = r"""axe.run({exclude: [["mjx-container > mjx-math"]]},
                     Object.assign({resultTypes: ["violations"]}, __OPTIONS__)).then(function (r) {
  return r.violations.map(function (v) {
    return {id: v.id, impact: v.impact, help: v.help, nodes: v.nodes.length,
            targets: v.nodes.slice(0, 3).map(function (n) {
              return n.target.join(" ") + " :: " + (n.html || "").slice(0, 120);
            })};
  });
})"""


def serve(site: Path):
    """A quiet HTTP server for ``site`` on 127.0.0.1; returns (base URL, server)."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(Quiet, directory=str(site)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{httpd.server_address[1]}", httpd


def site_pages(site: Path) -> list[str]:
    """Every page of the book (relative paths), the search page excluded."""
    pages = [str(p.relative_to(site)) for p in sorted(site.rglob("*.html"))
             if "_static" not in p.parts
             and p.name not in {"search.html", "genindex.html", "index.html"}]
    return [p for p in pages if not p.startswith("_")]


def walk_site(site: Path, pages: list[str] | None = None, *, shots: Path | None = None,
              shot_pages: set[str] = frozenset(), axe: bool = True,
              phone_sample: set[str] | None = None, verbose: bool = False) -> dict:
    """(page, width) -> the probe's record (+ ``axe``: the violations); and ``search``: the
    search page's result snippets for a query.

    axe-core runs every rule at 1280 px on every page; at 390 px the :data:`PHONE_RULES` on
    the pages of ``phone_sample`` (all pages when None) and :data:`PHONE_RULES_EVERY_PAGE`
    on the others."""
    pages = pages if pages is not None else site_pages(site)
    base, httpd = serve(site)
    axe_js = AXE.read_text() if axe else ""
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        browser = Browser(Path(tmp) / "profile")
        try:
            for page in pages:
                if verbose:
                    print(f"{page}", file=sys.stderr, flush=True)
                first = True
                for width, height in WIDTHS.items():
                    t0 = time.perf_counter()
                    if first:  # one load per page; the phone width re-lays it out
                        browser.open(f"{base}/{page}", width, height)
                    else:
                        browser.resize(width, height)
                    t1 = time.perf_counter()
                    if shots is not None and page in shot_pages:
                        name = page.replace("/", "-").removesuffix(".html")
                        browser.evaluate("window.scrollTo(0, 0); true")
                        browser.screenshot(shots / f"{name}-{width}px.png")
                    rec = browser.evaluate(PAGE_PROBE)
                    t2 = time.perf_counter()
                    if axe:
                        if first:
                            browser.evaluate(axe_js + "\n;true")
                        phone = (PHONE_RULES if phone_sample is None or page in phone_sample
                                 else PHONE_RULES_EVERY_PAGE)
                        opts = {} if first else {"runOnly": {"type": "rule", "values": phone}}
                        rec["axe"] = browser.evaluate(
                            AXE_RUN.replace("__OPTIONS__", json.dumps(opts)), timeout=120)
                    rec["seconds"] = {"load": round(t1 - t0, 2), "probe": round(t2 - t1, 2),
                                      "axe": round(time.perf_counter() - t2, 2)}
                    if verbose:
                        print(f"  {width} px: {rec['seconds']}", file=sys.stderr, flush=True)
                    results[(page, width)] = rec
                    first = False
            browser.open(f"{base}/search.html?q=policy+gradient", 1280, 800)
            results["search"] = browser.evaluate(SEARCH_PROBE, timeout=60)
        finally:
            browser.close()
            httpd.shutdown()
    return results


SEARCH_PROBE = r"""new Promise(function (done) {
  var t0 = Date.now();
  (function wait() {
    var items = document.querySelectorAll("#search-results li");
    if ((items.length < 3 || !document.querySelector("#search-results p")) &&
        Date.now() - t0 < 20000) {
      return setTimeout(wait, 100);
    }
    setTimeout(function () {
      done(Array.from(document.querySelectorAll("#search-results li"))
        .map(function (li) { return li.innerText; }));
    }, 300);
  })();
})"""


def bundle_path(url: str) -> str | None:
    """The path in the student repository that a launch or repository link opens (None: the
    link opens no file of it)."""
    parts = urlsplit(url)
    if parts.netloc == "colab.research.google.com":
        m = re.match(rf"/github/{STUDENT_REPO}/blob/[^/]+/(.+)", parts.path)
        return unquote(m.group(1)) if m else "<not the student repository>"
    if parts.netloc == "mybinder.org":
        m = re.search(r"urlpath=(?:lab/tree|tree)/([^&]+)", unquote(parts.query))
        if not parts.path.startswith(f"/v2/gh/{STUDENT_REPO}/"):
            return "<not the student repository>"
        return unquote(m.group(1)) if m else None
    if parts.netloc == "github.com" and parts.path.startswith(f"/{STUDENT_REPO}"):
        m = re.match(rf"/{STUDENT_REPO}/(?:blob|tree)/[^/]+/(.+)", parts.path)
        return unquote(m.group(1)) if m else None
    return None


def check_links(rec: dict, site: Path, base_path: str = "", bundle: Path | None = None
                ) -> list[str]:
    """What does not resolve among a page's links (empty list: everything does)."""
    bad = [f"#{a.lstrip('#')}: no such anchor on the page" for a in rec["anchors"]]
    for link in rec["links"]:
        parts = urlsplit(link["href"])
        if parts.scheme in {"http", "https"} and parts.hostname == "127.0.0.1":
            path = unquote(parts.path).lstrip("/")
            target = site / path
            if target.is_dir():
                target = target / "index.html"
            if not target.is_file():
                bad.append(f"{link['raw']} ({link['label']!r}): no such file {path}")
            continue
        launch = bundle_path(link["href"])
        if launch is None:
            continue
        if bundle is None:
            bad.append(f"{link['href']}: no bundle to check it against")
        elif not (bundle / launch).is_file():
            bad.append(f"{link['href']} ({link['label']!r}) opens {launch}, which the student "
                       "bundle does not hold")
        elif launch.endswith(".md"):
            bad.append(f"{link['href']} opens a Markdown file, which Colab cannot open")
    return bad


def serious(rec: dict) -> list[dict]:
    return [v for v in rec.get("axe", []) if v["impact"] in {"serious", "critical"}]


def summary(results: dict, site: Path, bundle: Path | None) -> dict:
    pages = sorted({p for p, _ in (k for k in results if isinstance(k, tuple))})
    out = {"pages": len(pages), "broken_links": 0, "broken_link_pages": 0,
           "axe_serious_critical": 0, "axe_all": 0, "axe_rules": {}, "tex": 0,
           "hscroll_390": 0, "cut": 0, "bytes": {}}
    for (page, width), rec in ((k, v) for k, v in results.items() if isinstance(k, tuple)):
        bad = check_links(rec, site, bundle=bundle)
        out["broken_links"] += len(bad)
        out["broken_link_pages"] += bool(bad)
        out["axe_serious_critical"] += sum(v["nodes"] for v in serious(rec))
        out["axe_all"] += sum(v["nodes"] for v in rec.get("axe", []))
        for v in rec.get("axe", []):
            key = f"{v['id']} ({v['impact']})"
            out["axe_rules"][key] = out["axe_rules"].get(key, 0) + v["nodes"]
        out["tex"] += len(rec["tex"])
        out["cut"] += len(rec["cut"]) + len(rec["overflow"])
        if width == 390 and rec["scrollWidth"] > 391:
            out["hscroll_390"] += 1
        if width == 1280:
            out["bytes"][page] = rec["bytes"]
    sizes = sorted(out["bytes"].values())
    out["bytes_min_median_max"] = [sizes[0], sizes[len(sizes) // 2], sizes[-1]] if sizes else []
    out["search_tex"] = sum(bool(re.search(r"\\\(|\\\)|\\[a-z]+", s))
                            for s in results.get("search", []))
    return out


if __name__ == "__main__":
    site = Path(sys.argv[1]).resolve()
    bundle = Path(sys.argv[2]).resolve() if len(sys.argv) > 2 else None
    t0 = time.perf_counter()
    res = walk_site(site, verbose=True)
    s = summary(res, site, bundle)
    s["seconds"] = round(time.perf_counter() - t0, 1)
    detail = {f"{k[0]}@{k[1]}": {"links": check_links(v, site, bundle=bundle),
                                 "tex": v["tex"], "cut": v["cut"], "overflow": v["overflow"][:5],
                                 "scrollWidth": v["scrollWidth"],
                                 "axe": [x for x in v.get("axe", [])],
                                 "bytes": v["bytes"], "bytesByType": v["bytesByType"],
                                 "seconds": v.get("seconds")}
              for k, v in res.items() if isinstance(k, tuple)}
    detail["search"] = res.get("search")
    raw = {f"{k[0]}|{k[1]}": v for k, v in res.items() if isinstance(k, tuple)}
    raw["search"] = res.get("search")
    Path((sys.argv[3] if len(sys.argv) > 3 else "walk.json") + ".raw").write_text(json.dumps(raw))
    Path(sys.argv[3] if len(sys.argv) > 3 else "walk.json").write_text(
        json.dumps({"summary": s, "detail": detail}, indent=1))
    print(json.dumps(s, indent=1))
