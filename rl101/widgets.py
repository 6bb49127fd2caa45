"""Interactive explorers for the chapters (ipywidgets), and their static stand-ins.

Widgets need a live Jupyter kernel, which the website does not have: each explorer comes with
a function that draws the same picture for a few fixed settings, for the page.

* :func:`grid_explorer` -- sliders for the noise, the discount and the living reward of a
  gridworld; every change re-solves it with :func:`rl101.dp.value_iteration` and redraws
  :func:`rl101.plots.value_heatmap` with the optimal actions.
* :func:`static_panel` -- the same heatmaps for a few settings, side by side, as one figure.

``ipywidgets`` is imported inside :func:`grid_explorer` only, so ``import rl101.widgets`` is
cheap and works where ipywidgets is not installed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import matplotlib.pyplot as plt
import numpy as np

from rl101 import dp, envs, plots

__all__ = ["GridResult", "solve_grid", "grid_explorer", "static_panel", "DEFAULT_SETTINGS"]

#: The settings :func:`static_panel` draws by default: the CS188 grid of the Lecture 13 deck
#: (noise 0.2, discount 0.9, no living reward), then one change at a time.
DEFAULT_SETTINGS: tuple[dict, ...] = (
    {"noise": 0.2, "gamma": 0.9, "living_reward": 0.0},
    {"noise": 0.0, "gamma": 0.9, "living_reward": 0.0},
    {"noise": 0.5, "gamma": 0.9, "living_reward": 0.0},
    {"noise": 0.2, "gamma": 0.5, "living_reward": 0.0},
)


class GridResult(NamedTuple):
    """A solved gridworld: the MDP, its values ``V`` (S,) and optimal actions ``policy``
    (S, A) (every optimal action of a state shares its probability), or ``None`` for both
    with a ``message`` saying why there is no solution."""

    mdp: envs.GridMDP
    V: np.ndarray | None
    policy: np.ndarray | None
    n_iter: int
    message: str


def solve_grid(
    layout="book",
    *,
    noise: float = 0.2,
    gamma: float = 0.9,
    living_reward: float = 0.0,
    tol: float = 1e-6,
    tie_tol: float = 1e-5,
    max_iter: int = 20_000,
) -> GridResult:
    r"""Build ``envs.gridworld(layout, ...)`` and solve it with ``dp.value_iteration``.

    The optimal actions are ``dp.greedy_policy(mdp, V, ties="uniform", tol=tie_tol)``: a
    tolerance well above value iteration's error (:math:`\epsilon / 2` with
    :math:`\epsilon` = ``tol``) so that equally good actions all show.

    With ``gamma = 1`` and a positive living reward the values are unbounded (staying forever
    pays forever): the result then has ``V = None`` and a ``message`` instead of running
    value iteration for ever. A non-converging run (``max_iter`` sweeps) is reported the same
    way.
    """
    mdp = envs.gridworld(layout, noise=noise, living_reward=living_reward, gamma=gamma)
    if gamma >= 1 and living_reward > 0:
        return GridResult(mdp, None, None, 0,
                          "γ = 1 with a positive living reward: never ending pays for ever, "
                          "the values are unbounded. Lower γ below 1.")
    try:
        sol = dp.value_iteration(mdp, tol=tol, max_iter=max_iter)
    except ValueError as err:
        return GridResult(mdp, None, None, max_iter, f"value iteration failed: {err}")
    policy = dp.greedy_policy(mdp, sol.V, ties="uniform", tol=tie_tol)
    return GridResult(mdp, sol.V, policy, sol.info["n_iter"], "")


def _title(noise: float, gamma: float, living_reward: float) -> str:
    return f"noise {noise:g}, γ = {gamma:g}, living reward {living_reward:g}"


def _draw(res: GridResult, ax, *, title: str | None = None, **heatmap_kw):
    """Draw a :class:`GridResult` on ``ax``: the heatmap, or the message on an empty grid."""
    m = res.mdp
    if res.V is None:
        plots.value_heatmap(m, np.zeros(m.n_states), ax=ax, show_values=False,
                            title=title, **heatmap_kw)
        ax.text(0.5, 0.5, res.message, transform=ax.transAxes, ha="center", va="center",
                wrap=True, fontsize=10,
                bbox=dict(boxstyle="round", facecolor="white", edgecolor="grey"))
        return ax
    return plots.value_heatmap(m, res.V, res.policy, ax=ax, title=title, **heatmap_kw)


def grid_explorer(
    layout="book",
    *,
    noise: float = 0.2,
    gamma: float = 1.0,
    living_reward: float = -0.04,
    figsize: tuple[float, float] = (6.5, 4.2),
):
    """An interactive gridworld: sliders for noise, discount and living reward.

    Each change rebuilds ``envs.gridworld(layout, noise=..., gamma=..., living_reward=...)``,
    solves it with value iteration (:func:`solve_grid`) and redraws the values with every
    optimal action. Sliders: noise 0..0.5, discount 0.5..1, living reward -2..+1; they start
    at Russell & Norvig's setting (0.2, 1, -0.04). Run it in Jupyter (the website cannot run
    widgets; see :func:`static_panel`).

    Returns
    -------
    ipywidgets.interactive
        Display it (the last expression of a cell) to get the sliders and the figure.
    """
    import ipywidgets as widgets  # only here: importing this module stays cheap

    style = {"description_width": "initial"}
    sliders = dict(
        noise=widgets.FloatSlider(value=noise, min=0.0, max=0.5, step=0.05,
                                  description="noise", continuous_update=False, style=style),
        gamma=widgets.FloatSlider(value=gamma, min=0.5, max=1.0, step=0.01,
                                  description="discount γ", continuous_update=False,
                                  style=style),
        living_reward=widgets.FloatSlider(value=living_reward, min=-2.0, max=1.0, step=0.01,
                                          description="living reward",
                                          continuous_update=False, style=style),
    )

    def show(noise: float, gamma: float, living_reward: float) -> None:
        res = solve_grid(layout, noise=noise, gamma=gamma, living_reward=living_reward)
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
        title = _title(noise, gamma, living_reward)
        if res.V is not None:
            title += f"  ({res.n_iter} sweeps)"
        _draw(res, ax, title=title, colorbar=res.V is not None)
        plt.show()

    return widgets.interactive(show, **sliders)


def static_panel(
    settings: Sequence[Mapping[str, float]] | None = None,
    *,
    layout="book",
    ncols: int | None = None,
    panel_size: tuple[float, float] | None = None,
    suptitle: str | None = None,
    **heatmap_kw,
):
    """The explorer's picture for a few fixed settings, as one static figure (for the site).

    Parameters
    ----------
    settings : sequence of mappings
        Each with ``noise``, ``gamma`` and ``living_reward`` (missing keys: 0.2, 0.9, 0);
        default :data:`DEFAULT_SETTINGS`.
    layout : str or sequence of str
        The gridworld, as for :func:`rl101.envs.gridworld`.
    ncols, panel_size, suptitle, **heatmap_kw
        As for :func:`rl101.plots.policy_grid_panel`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    settings = DEFAULT_SETTINGS if settings is None else tuple(settings)
    if not settings:
        raise ValueError("static_panel needs at least one setting")
    n = len(settings)
    results = []
    for setting in settings:
        kw = {"noise": 0.2, "gamma": 0.9, "living_reward": 0.0, **setting}
        results.append((kw, solve_grid(layout, **kw)))
    ncols = min(n, 4) if ncols is None else int(ncols)
    nrows = -(-n // ncols)
    w, h = panel_size if panel_size is not None else plots.grid_panel_size(results[0][1].mdp)
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows),
                             layout="constrained", squeeze=False)
    heatmap_kw.setdefault("fontsize", 9)
    for ax, (kw, res) in zip(axes.flat, results, strict=False):
        _draw(res, ax, title=_title(kw["noise"], kw["gamma"], kw["living_reward"]),
              **heatmap_kw)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    if suptitle:
        fig.suptitle(suptitle)
    return fig
