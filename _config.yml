# Jupyter Book 1 configuration (the repository root is the book root).
title: "rl101: reinforcement learning, from MDPs to AlphaZero"
author: the rl101 course team
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns:
  - course
  - tests
  - rl101
  - benchmarks
  - _build
  - .venv
  - "**.ipynb_checkpoints"
  - README.md
  - test-artifacts
  - .pytest_cache
  - .ruff_cache
  - .hypothesis
  - .ci
  - .git

execute:
  execute_notebooks: cache
  cache: ""
  timeout: 300
  allow_errors: false
  # exercise pages are the student notebooks: shown as handed out, never executed
  exclude_patterns:
    - "book/exercises/*"

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution
    - html_image

# Launch buttons and the repository button open the public *student* repository, written by
# `rl101 bundle DIR`; it holds book/exercises/*.ipynb at the same paths as this site.
repository:
  url: https://github.com/rl101-course/rl101-student
  path_to_book: ""
  branch: main

launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: https://mybinder.org
  colab_url: https://colab.research.google.com
  thebe: false

html:
  # the website's address (the student bundle's README links to it)
  baseurl: https://rl101-course.github.io/rl101/
  use_repository_button: true
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true

latex:
  latex_documents:
    targetname: rl101.tex

sphinx:
  extra_extensions:
    - rl101.instructor.sphinx_math
    - rl101.instructor.sphinx_site
  config:
    html_copy_source: false
    # the book's own CSS (book/_static/rl101.css: wide equations scroll)
    html_static_path: ["book/_static"]
    html_css_files: ["rl101.css"]
    # deferred, and before MathJax (priority 500): see book/_static/rl101.js
    html_js_files: [["rl101.js", {"defer": "defer", "priority": 200}]]
    # one search box: the header's search button stays; the sidebar's search field goes
    # (sphinx-book-theme's default sidebar minus search-button-field.html)
    html_sidebars:
      "**": ["navbar-logo.html", "icon-links.html", "sbt-sidebar-nav.html"]
    html_show_sourcelink: false
    nb_execution_show_tb: true
    nb_merge_streams: true
    suppress_warnings: ["mystnb.unknown_mime_type"]
