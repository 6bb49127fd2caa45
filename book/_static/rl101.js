/* rl101 website behaviour (issue 19); loaded (deferred) before MathJax on every page.
 *
 * 1. TeX in cell outputs: an HTML table that a page's code prints (chapter 9's step sizes,
 *    "$\alpha = 2^{-13}$") is outside what MathJax typesets (MyST marks only its own maths):
 *    such $...$ become inline maths before MathJax starts.
 * 2. Figures of cell outputs open full size on a tap (multi-panel figures are small on a
 *    phone): each becomes a link to its image file.
 * 3. Search snippets: Sphinx cuts them from the pages' HTML, where maths is TeX source
 *    ("\(n\)"): the delimiters go and the commonest commands become their symbols.
 */
(function () {
  "use strict";
  var TEXISH = /\$([^$\n]*[\\^_{][^$\n]*)\$/;

  function texInOutputs() {
    if (!document.querySelector('script[src*="mathjax"]')) { return; }
    document.querySelectorAll(".cell_output td, .cell_output th, .cell_output li, " +
                              ".cell_output p").forEach(function (el) {
      var walker = document.createTreeWalker(el, NodeFilter.SHOW_TEXT), texts = [];
      while (walker.nextNode()) { texts.push(walker.currentNode); }
      texts.forEach(function (node) {
        var text = node.nodeValue, m, frag = null;
        while ((m = TEXISH.exec(text)) !== null) {
          frag = frag || document.createDocumentFragment();
          frag.appendChild(document.createTextNode(text.slice(0, m.index)));
          var span = document.createElement("span");
          span.className = "math notranslate nohighlight";
          span.textContent = "\\(" + m[1] + "\\)";
          frag.appendChild(span);
          text = text.slice(m.index + m[0].length);
        }
        if (frag) {
          frag.appendChild(document.createTextNode(text));
          node.parentNode.replaceChild(frag, node);
        }
      });
    });
  }

  function zoomableFigures() {
    document.querySelectorAll(".cell_output img").forEach(function (img) {
      if (img.closest("a")) { return; }
      var a = document.createElement("a");
      a.href = img.getAttribute("src");
      a.className = "rl101-figure-link";
      a.title = "Open the figure full size";
      img.parentNode.insertBefore(a, img);
      a.appendChild(img);
    });
  }

  var SYMBOLS = {alpha: "α", beta: "β", gamma: "γ", delta: "δ", epsilon: "ε", varepsilon: "ε",
    zeta: "ζ", eta: "η", theta: "θ", kappa: "κ", lambda: "λ", mu: "μ", nu: "ν", xi: "ξ",
    pi: "π", rho: "ρ", sigma: "σ", tau: "τ", phi: "φ", varphi: "φ", chi: "χ", psi: "ψ",
    omega: "ω", Delta: "Δ", Gamma: "Γ", Pi: "Π", Sigma: "Σ", Omega: "Ω", sum: "Σ",
    infty: "∞", leftarrow: "←", rightarrow: "→", to: "→", le: "≤", leq: "≤", ge: "≥",
    geq: "≥", ne: "≠", neq: "≠", approx: "≈", times: "×", cdot: "·", in: "∈", mid: "|",
    max: "max", min: "min", log: "log", ln: "ln", exp: "exp", nabla: "∇", partial: "∂"};

  function plainTex(tex) {
    return tex.replace(/\\(?:mathbf|mathcal|mathrm|operatorname\*?|text|hat|bar|tilde|bm)\s*/g, "")
      .replace(/\\([A-Za-z]+)/g, function (all, name) {
        return Object.prototype.hasOwnProperty.call(SYMBOLS, name) ? SYMBOLS[name] : name;
      })
      .replace(/\\[,;:! ]/g, " ").replace(/[{}]/g, "").replace(/\s+/g, " ").trim();
  }

  function cleanSearch(root) {
    var walker = document.createTreeWalker(root, NodeFilter.SHOW_TEXT);
    var nodes = [];
    while (walker.nextNode()) { nodes.push(walker.currentNode); }
    nodes.forEach(function (node) {
      var t = node.nodeValue;
      if (t.indexOf("\\") < 0 && t.indexOf("$") < 0) { return; }
      var u = t.replace(/\\\((.*?)\\\)/g, function (a, b) { return plainTex(b); })
        .replace(/\\\[(.*?)\\\]/g, function (a, b) { return plainTex(b); })
        .replace(/\$\$?([^$]+)\$\$?/g, function (a, b) { return plainTex(b); });
      // a snippet cut inside a formula keeps one delimiter and the TeX after it
      u = u.replace(/\\[()\[\]]/g, " ");
      if (/\\[A-Za-z]/.test(u)) { u = plainTex(u); }
      if (u !== t) { node.nodeValue = u; }
    });
  }

  function searchResults() {
    var results = document.getElementById("search-results");
    if (!results) { return; }
    cleanSearch(results);
    new MutationObserver(function () { cleanSearch(results); })
      .observe(results, {childList: true, subtree: true, characterData: true});
  }

  // a display formula wider than the column scrolls in its own box (rl101.css): keyboard
  // users must be able to reach and scroll it too
  function focusableScrollers() {
    document.querySelectorAll('mjx-container[display="true"]').forEach(function (el) {
      if (el.scrollWidth > el.clientWidth + 1 && !el.hasAttribute("tabindex")) {
        el.setAttribute("tabindex", "0");
      }
    });
  }

  // names that say what a control shows (axe-core: summary-name, label-content-name-mismatch):
  // the sidebar's "show the sections" toggles have no name; the code-cell toggles and the
  // search button have an aria-label that hides their visible text ("Show code cell source",
  // "Search Ctrl+K")
  function names() {
    document.querySelectorAll("nav summary, .bd-sidenav summary").forEach(function (s) {
      if (s.textContent.trim() || s.getAttribute("aria-label")) { return; }
      var li = s.closest("li"), a = li && li.querySelector("a");
      s.setAttribute("aria-label", "Sections of " + (a ? a.textContent.trim() : "this page"));
    });
    document.querySelectorAll("summary[aria-label], button.search-button-field[aria-label]")
      .forEach(function (el) {
        var text = el.textContent.replace(/\s+/g, " ").trim();
        if (text && text !== el.getAttribute("aria-label")) { el.removeAttribute("aria-label"); }
      });
  }

  // MathJax reads its configuration (Sphinx's inline window.MathJax) when it starts, after
  // this deferred script: make the wide formulas focusable once it has typeset them
  if (window.MathJax && !window.MathJax.version) {
    window.MathJax.startup = window.MathJax.startup || {};
    window.MathJax.startup.pageReady = function () {
      return MathJax.startup.defaultPageReady().then(focusableScrollers);
    };
  }
  window.addEventListener("resize", focusableScrollers);

  texInOutputs();  // deferred: the document is parsed, MathJax has not started yet
  function ready() {
    zoomableFigures();
    searchResults();
    names();
  }
  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", ready);
  } else { ready(); }
})();
