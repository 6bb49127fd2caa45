"""Smoke tests of rl101.plots and rl101.widgets: every figure draws on small inputs, headless.

These check that the functions run, return what they promise (an Axes with labels or a
title, an array of Axes, a Figure, an ipywidgets ``interactive``) and reject bad input with
a clear error; what the pictures look like is checked by eye in the chapters.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # before pyplot: no display needed

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.text import Annotation  # noqa: E402

from rl101 import dp, envs, plots, widgets  # noqa: E402


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def book():
    mdp = envs.gridworld("book", noise=0.2, living_reward=-0.04, gamma=1.0)
    return mdp, dp.value_iteration(mdp, keep_history=True)


def n_arrows(ax: Axes) -> int:
    return sum(isinstance(c, Annotation) and c.arrow_patch is not None for c in ax.texts)


def labelled(ax: Axes) -> bool:
    return bool(ax.get_xlabel()) and bool(ax.get_ylabel()) and bool(ax.get_title())


# -- value_heatmap -------------------------------------------------------------------------
def test_value_heatmap_values_only(book):
    mdp, sol = book
    ax = plots.value_heatmap(mdp, sol.V)
    assert isinstance(ax, Axes)
    assert labelled(ax)
    assert n_arrows(ax) == 0
    shown = {t.get_text() for t in ax.texts}
    assert {"0.81", "0.87", "0.92", "0.39"} <= shown  # Russell & Norvig's values
    assert {"+1", "-1"} <= shown  # the exits show their reward


def test_value_heatmap_deterministic_policy_one_arrow_per_free_cell(book):
    mdp, sol = book
    fig, ax = plt.subplots()
    out = plots.value_heatmap(mdp, sol.V, sol.pi, ax=ax, title="R&N", coords="xy",
                              colorbar=True)
    assert out is ax
    assert ax.get_title() == "R&N"
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "y")
    free = ~mdp.terminal  # walls are terminal in the MDP
    assert n_arrows(ax) == int(free.sum())  # 9 cells, one arrow each
    assert len(fig.axes) == 2  # the colour bar


def test_value_heatmap_stochastic_policy_arrow_per_positive_action(book):
    mdp, sol = book
    S, A = mdp.shape
    policy = np.zeros((S, A))
    policy[:, envs.UP] = 0.5
    policy[:, envs.LEFT] = 0.25
    policy[:, envs.RIGHT] = 0.25
    ax = plots.value_heatmap(mdp, sol.V, policy, show_values=False)
    assert n_arrows(ax) == 3 * int((~mdp.terminal).sum())
    assert not any(t.get_text() == "0.81" for t in ax.texts)


def test_value_heatmap_arrow_directions_follow_the_action_order():
    mdp = envs.gridworld(["...", ".G."], noise=0.0)  # 2x3, goal at the bottom middle
    V = np.zeros(mdp.n_states)
    for action, (d_row, d_col) in zip((envs.UP, envs.RIGHT, envs.DOWN, envs.LEFT), envs.MOVES,
                                      strict=True):
        ax = plots.value_heatmap(mdp, V, np.full(mdp.n_states, action), show_values=False)
        arrows = [t for t in ax.texts if isinstance(t, Annotation)]
        (x0, y0), (x1, y1) = arrows[0].xyann, arrows[0].xy
        # image coordinates: x = column, y = row (row 0 at the top)
        assert np.sign(x1 - x0) == d_col and np.sign(y1 - y0) == d_row
        plt.close(ax.figure)


def test_value_heatmap_rejects_bad_shapes(book):
    mdp, sol = book
    with pytest.raises(ValueError, match="shape"):
        plots.value_heatmap(mdp, sol.V[:-1])
    with pytest.raises(ValueError, match="policy"):
        plots.value_heatmap(mdp, sol.V, np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="coords"):
        plots.value_heatmap(mdp, sol.V, coords="polar")


def test_policy_grid_panel(book):
    mdp, sol = book
    history = sol.info["history"]
    panels = [(mdp, history[0]), (mdp, history[1], sol.pi),
              {"mdp": mdp, "V": sol.V, "pi": sol.pi, "title": "final"}]
    axes = plots.policy_grid_panel(panels, ncols=2, shared_scale=True, fontsize=8)
    assert len(axes) == 3 and all(isinstance(ax, Axes) for ax in axes)
    assert axes[2].get_title() == "final"
    assert all(labelled(ax) for ax in axes)
    limits = {ax.images[0].get_clim() for ax in axes}
    assert len(limits) == 1  # one colour scale
    with pytest.raises(ValueError):
        plots.policy_grid_panel([])


# -- convergence and learning curves -------------------------------------------------------
def test_convergence(book):
    little = envs.little_mdp()
    sol = dp.value_iteration(little)
    ax = plots.convergence(sol.info["deltas"], gamma=little.gamma,
                           threshold=sol.info["threshold"], label="little MDP")
    assert isinstance(ax, Axes) and labelled(ax)
    assert ax.get_yscale() == "log"
    assert len(ax.lines) == 3  # residuals, gamma^k slope, threshold
    ax2 = plots.convergence(book[1].info["deltas"], ax=ax)  # add a curve
    assert ax2 is ax and len(ax.lines) == 4
    with pytest.raises(ValueError):
        plots.convergence([])


def test_learning_curves():
    rng = np.random.default_rng(0)
    returns = rng.normal(size=(5, 40)).cumsum(axis=1)
    ax = plots.learning_curves(returns, label="random walk", smooth=5)
    assert isinstance(ax, Axes) and labelled(ax)
    (line,) = ax.lines
    assert line.get_xdata()[0] == 5 and len(line.get_xdata()) == 36
    assert len(ax.collections) == 1  # the band
    ax = plots.learning_curves(returns, band="std", xlabel="step", ylabel="G")
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("step", "G")
    ax = plots.learning_curves(returns[0])  # one run: no band
    assert len(ax.collections) == 0
    with pytest.raises(ValueError):
        plots.learning_curves(returns, smooth=0)
    with pytest.raises(ValueError):
        plots.learning_curves(returns, band="iqr")


def test_action_values():
    dice = envs.dice21()
    sol = dp.policy_iteration(dice)
    Q = dp.q_from_v(dice, sol.V)[:21]
    ax = plots.action_values(Q, x=np.arange(1, 22), actions=dice.actions, xlabel="score")
    assert isinstance(ax, Axes) and labelled(ax)
    assert len(ax.lines) == 2
    with pytest.raises(ValueError):
        plots.action_values(Q, actions=["roll"])


# -- mdp_graph ----------------------------------------------------------------------------
def test_mdp_graph_little_mdp():
    little = envs.little_mdp()
    ax = plots.mdp_graph(little, pi=np.zeros(3, dtype=int))
    assert isinstance(ax, Axes) and ax.get_title()
    labels = [t.get_text() for t in ax.texts]
    assert {"0", "1", "2"} <= set(labels)  # the states
    assert "a (1, 1)" in labels  # the paying move from 2 to 0
    assert any("b (1, 0)" in t and "c (1, 0)" in t for t in labels)  # stacked self-loops
    assert len(ax.patches) >= 3  # the state circles


def test_mdp_graph_stochastic_and_terminal():
    P = np.zeros((2, 1, 2))
    P[0, 0] = [0.25, 0.75]
    P[1, 0, 1] = 1.0
    R = np.zeros((2, 1, 2))
    R[0, 0, 1] = 2.0
    from rl101.mdp import MDP

    mdp = MDP(P, R, 0.9, terminal=[False, True], actions=["go"])
    ax = plots.mdp_graph(mdp, pos=[(0, 0), (1, 0)])
    labels = [t.get_text() for t in ax.texts]
    assert "go (0.75, 2)" in labels and "go (0.25, 0)" in labels
    with pytest.raises(ValueError, match="at most"):
        plots.mdp_graph(envs.dice21())


# -- widgets -------------------------------------------------------------------------------
def test_widgets_module_does_not_import_ipywidgets_eagerly():
    import importlib
    import sys

    saved = {k: sys.modules.pop(k) for k in list(sys.modules) if k.startswith("ipywidgets")}
    try:
        importlib.reload(widgets)
        assert not any(k.startswith("ipywidgets") for k in sys.modules)
    finally:
        sys.modules.update(saved)
        importlib.reload(widgets)


def test_grid_explorer_builds_headless():
    ipywidgets = pytest.importorskip("ipywidgets")
    explorer = widgets.grid_explorer()
    assert isinstance(explorer, ipywidgets.interactive)
    sliders = {w.description: w for w in explorer.children if hasattr(w, "min")}
    assert set(sliders) == {"noise", "discount γ", "living reward"}
    assert (sliders["noise"].min, sliders["noise"].max) == (0.0, 0.5)
    assert (sliders["discount γ"].min, sliders["discount γ"].max) == (0.5, 1.0)
    assert (sliders["living reward"].min, sliders["living reward"].max) == (-2.0, 1.0)
    # moving a slider re-solves and redraws (interactive only logs a callback's exception,
    # so call the callback directly too), unbounded settings included
    sliders["living reward"].value = 0.5
    sliders["discount γ"].value = 1.0
    assert explorer.result is None
    for gamma, living_reward in [(1.0, 0.5), (0.9, -2.0), (1.0, 0.0)]:
        explorer.f(noise=0.1, gamma=gamma, living_reward=living_reward)
        assert plt.gcf().axes and plt.gcf().axes[0].get_title().startswith("noise 0.1")
        plt.close("all")


def test_solve_grid():
    res = widgets.solve_grid("book", noise=0.2, gamma=1.0, living_reward=-0.04)
    assert res.message == ""
    np.testing.assert_allclose(res.V[0], 0.8115582, atol=1e-6)  # R&N's 0.812
    np.testing.assert_allclose(res.policy.sum(axis=1), 1.0)
    unbounded = widgets.solve_grid("book", gamma=1.0, living_reward=1.0)
    assert unbounded.V is None and "unbounded" in unbounded.message


def test_static_panel_returns_a_figure():
    fig = widgets.static_panel()
    assert isinstance(fig, Figure)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == len(widgets.DEFAULT_SETTINGS)
    assert all(ax.get_title() for ax in visible)
    fig = widgets.static_panel([{"gamma": 1.0, "living_reward": 1.0}, {"noise": 0.0}],
                               ncols=2, coords="xy")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("unbounded" in t for t in texts)
    with pytest.raises(ValueError):
        widgets.static_panel([])


@pytest.mark.parametrize("kind", sorted(plots.BACKUPS))
def test_backup_diagram_draws_the_nodes_of_its_backup(kind):
    """A full backup has `branching` children per node, a sampled one a single child; the
    maxima carry an arc; Monte Carlo ends in a terminal square."""
    from matplotlib.patches import Arc, Circle, Rectangle

    ax = plots.backup_diagram(kind, branching=3)
    spec = plots.BACKUPS[kind]
    expected, width = 1, 1
    for n in spec["samples"]:
        width *= n or 3
        expected += width
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    squares = [p for p in ax.patches if isinstance(p, Rectangle)]
    arcs = [p for p in ax.patches if isinstance(p, Arc)]
    assert len(circles) + len(squares) == expected
    assert len(squares) == (1 if spec["terminal"] else 0)
    n_max = sum(int(np.prod([s or 3 for s in spec["samples"][:lev]])) for lev in spec["max"])
    assert len(arcs) == n_max
    assert ax.get_title()


def test_backup_diagram_rejects_unknown_kinds():
    with pytest.raises(ValueError, match="unknown backup"):
        plots.backup_diagram("v_star_star")
    with pytest.raises(ValueError, match="branching"):
        plots.backup_diagram("v_pi", branching=1)
