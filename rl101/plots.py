r"""Figures for the chapters: value heatmaps with policy arrows, convergence of value
iteration, learning curves, and small MDPs drawn as graphs.

Matplotlib only, and no algorithm: every function draws what it is given (values, policies,
residuals, returns) and computes nothing but the geometry of the picture. Algorithms that a
figure wants to watch expose their iterates instead (``info["deltas"]``, ``info["history"]``
of :func:`rl101.dp.value_iteration`, the ``history`` of the learners).

Every function takes an optional ``ax`` (a new figure is made when it is omitted) and returns
the :class:`~matplotlib.axes.Axes` it drew on (:func:`policy_grid_panel`: an array of them),
with labelled axes or a title, so that chapters can arrange and annotate them further.

Gridworld conventions (:mod:`rl101.envs.gridworld`): state ``s = row * ncol + col``, row 0 at
the top, actions ``UP, RIGHT, DOWN, LEFT`` whose moves are :data:`rl101.envs.MOVES`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colors as mcolors
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Rectangle
from matplotlib.ticker import MaxNLocator

from rl101.envs.gridworld import MOVES, START
from rl101.mdp import MDP, as_policy_matrix

__all__ = [
    "value_heatmap",
    "policy_grid_panel",
    "grid_panel_size",
    "convergence",
    "learning_curves",
    "action_values",
    "mdp_graph",
    "backup_diagram",
]

WALL_COLOUR = "#404040"
#: arrow length (in cells) of a cell's only action, and of the most probable of several
_ARROW = 0.34
_ARROW_MANY = 0.27


def _new_ax(ax: Axes | None, figsize: tuple[float, float]) -> Axes:
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def _text_colour(rgba) -> str:
    """Black or white, whichever reads better on the background colour ``rgba``."""
    r, g, b = mcolors.to_rgb(rgba)
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"


def _grid_title(mdp) -> str:
    parts = []
    if getattr(mdp, "noise", None) is not None:
        parts.append(f"noise {mdp.noise:g}")
    parts.append(f"γ = {mdp.gamma:g}")
    if getattr(mdp, "living_reward", None) is not None:
        parts.append(f"living reward {mdp.living_reward:g}")
    return ", ".join(parts)


# -------------------------------------------------------------------------------------------
# gridworlds
# -------------------------------------------------------------------------------------------
def value_heatmap(
    mdp,
    V,
    pi=None,
    *,
    ax: Axes | None = None,
    title: str | None = None,
    cmap: str = "RdYlGn",
    fmt: str = "{:.2f}",
    show_values: bool = True,
    vmin: float | None = None,
    vmax: float | None = None,
    colorbar: bool = False,
    coords: str = "rowcol",
    fontsize: float = 10,
    arrow_colour: str = "black",
) -> Axes:
    r"""A gridworld's values as a heatmap, with the policy drawn as arrows.

    Parameters
    ----------
    mdp : rl101.envs.GridMDP
        The gridworld (``gridworld(...)``); its ``nrow``, ``ncol``, ``walls``, ``terminal``
        and ``cell_rewards`` place the cells.
    V : array (S,)
        State values. Terminal cells are coloured and labelled by their reward (``+1``,
        ``-1``) and outlined; walls are dark grey.
    pi : array (S,) of ints, or (S, A), optional
        A deterministic policy draws one arrow per cell; a stochastic one draws an arrow for
        every action of positive probability, its length proportional to the probability
        (the most probable action of the cell gets the full length). Ties from
        ``rl101.dp.greedy_policy(..., ties="uniform")`` show every optimal action.
    ax : Axes, optional
    title : str, optional
        Default: the gridworld's noise, discount and living reward.
    cmap : str
        Colour map; ``vmin``/``vmax`` default to a range symmetric about 0, so that with
        ``"RdYlGn"`` positive values are green and negative ones red.
    fmt : str
        Format of the printed values.
    show_values : bool
        Print each non-terminal cell's value.
    colorbar : bool
        Add a colour bar labelled "value".
    coords : {"rowcol", "xy"}
        Tick labels: ``row``/``column`` from the top-left (the code's ``row * ncol + col``),
        or Russell & Norvig's ``(x, y)`` from ``(1, 1)`` at the bottom-left.
    fontsize : float
        Size of the printed values (rewards and the arrows scale with it).

    Returns
    -------
    Axes
    """
    S = mdp.n_states
    V = np.asarray(V, dtype=float)
    if V.shape != (S,):
        raise ValueError(f"V must have shape ({S},); got {V.shape}")
    if coords not in ("rowcol", "xy"):
        raise ValueError(f"coords must be 'rowcol' or 'xy'; got {coords!r}")
    nrow, ncol = mdp.nrow, mdp.ncol
    cell = min(1.3, 9.0 / ncol, 7.0 / nrow)  # inches per cell of a new figure
    ax = _new_ax(ax, (cell * ncol + 1.2, cell * nrow + 0.6))

    grid = mdp.as_grid(V, terminal_rewards=True)  # (nrow, ncol), NaN on walls
    finite = grid[np.isfinite(grid)]
    span = float(np.max(np.abs(finite))) if finite.size else 1.0
    span = span if span > 0 else 1.0
    norm = mcolors.Normalize(-span if vmin is None else vmin, span if vmax is None else vmax)
    colour_map = plt.get_cmap(cmap).with_extremes(bad=WALL_COLOUR)
    image = ax.imshow(np.ma.masked_invalid(grid), cmap=colour_map, norm=norm,
                      interpolation="nearest")

    # white lines between cells
    ax.set_xticks(np.arange(-0.5, ncol), minor=True)
    ax.set_yticks(np.arange(-0.5, nrow), minor=True)
    ax.grid(which="minor", color="white", linewidth=2)
    ax.tick_params(which="minor", length=0)
    if coords == "rowcol":
        ax.set_xticks(range(ncol))
        ax.set_yticks(range(nrow))
        ax.set_xlabel("column")
        ax.set_ylabel("row")
    else:
        ax.set_xticks(range(ncol), [str(c + 1) for c in range(ncol)])
        ax.set_yticks(range(nrow), [str(nrow - r) for r in range(nrow)])
        ax.set_xlabel("x")
        ax.set_ylabel("y")

    probs = None
    if pi is not None:
        probs = as_policy_matrix(pi, S, mdp.n_actions)
    walls = np.asarray(mdp.walls)
    exits = np.asarray(mdp.terminal) & ~walls
    cliffs = np.asarray(getattr(mdp, "cliffs", np.zeros(S, dtype=bool)))
    chars = getattr(mdp, "chars", None)
    with_arrows = probs is not None

    for s in range(S):
        r, c = divmod(s, ncol)
        if walls[s]:
            continue
        colour = _text_colour(colour_map(norm(grid[r, c])))
        if exits[s]:
            reward = grid[r, c]
            ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, edgecolor="black",
                                   linewidth=3, zorder=3))
            ax.text(c, r, f"{reward:+g}", ha="center", va="center", color=colour,
                    fontsize=1.3 * fontsize, fontweight="bold", zorder=4)
            continue
        if chars is not None and chars[s] == START:
            ax.text(c - 0.44, r - 0.44, "S", ha="left", va="top", color=colour,
                    fontsize=0.8 * fontsize, zorder=4)
        if cliffs[s]:
            ax.text(c, r, "cliff", ha="center", va="center", color=colour,
                    fontsize=0.8 * fontsize, zorder=4)
            continue
        if show_values:
            y = r + 0.3 if with_arrows else r
            ax.text(c, y, fmt.format(V[s]), ha="center", va="center", color=colour,
                    fontsize=fontsize, zorder=4)
        if with_arrows:
            _cell_arrows(ax, c, r - 0.12 if show_values else r, probs[s], arrow_colour,
                         scale=fontsize / 10)

    if colorbar:
        ax.figure.colorbar(image, ax=ax, label="value", shrink=0.85)
    ax.set_title(_grid_title(mdp) if title is None else title)
    return ax


def _cell_arrows(ax: Axes, x: float, y: float, p: np.ndarray, colour: str, *,
                 scale: float) -> None:
    """Arrows for the actions of probability ``p`` (A,) in the cell centred at ``(x, y)``.

    One action: an arrow centred on the cell. Several: arrows from the centre, each as long
    as its probability relative to the most probable one.
    """
    acts = np.flatnonzero(p > 0)
    if acts.size == 0:
        return
    props = dict(arrowstyle="-|>", color=colour, linewidth=1.6 * scale, shrinkA=0, shrinkB=0,
                 mutation_scale=13 * scale)
    for a in acts:
        d_row, d_col = MOVES[a]
        if acts.size == 1:
            length = _ARROW
            start = (x - d_col * length / 2, y - d_row * length / 2)
            end = (x + d_col * length / 2, y + d_row * length / 2)
        else:
            length = _ARROW_MANY * p[a] / p[acts].max()
            start = (x, y)
            end = (x + d_col * length, y + d_row * length)
        ax.annotate("", xy=end, xytext=start, arrowprops=props, zorder=5)


def policy_grid_panel(
    panels: Sequence,
    *,
    ncols: int | None = None,
    axes=None,
    panel_size: tuple[float, float] | None = None,
    suptitle: str | None = None,
    shared_scale: bool = False,
    **heatmap_kw,
) -> np.ndarray:
    """Several :func:`value_heatmap` panels side by side (one per parameter setting, sweep...).

    Parameters
    ----------
    panels : sequence
        Each item is a mapping with keys ``mdp``, ``V`` and optionally ``pi``, ``title``, or a
        tuple ``(mdp, V)``, ``(mdp, V, pi)`` or ``(mdp, V, pi, title)``.
    ncols : int, optional
        Panels per row (default: all in one row, at most 4 per row).
    axes : array of Axes, optional
        Draw into these instead of a new figure.
    panel_size : (width, height), optional
        Inches per panel for a new figure; default :func:`panel_size` of the first grid.
    suptitle : str, optional
        A title over the whole figure.
    shared_scale : bool
        One colour scale for every panel (symmetric about 0; for values that change sweep by
        sweep); otherwise each panel has its own.
    **heatmap_kw
        Passed to :func:`value_heatmap` (``fmt``, ``fontsize``, ``coords``, ...).

    Returns
    -------
    ndarray of Axes
        Flat, one per panel; ``axes[0].figure`` is the figure.
    """
    items = [_panel_item(p) for p in panels]
    n = len(items)
    if n == 0:
        raise ValueError("policy_grid_panel needs at least one panel")
    if axes is None:
        ncols = min(n, 4) if ncols is None else int(ncols)
        nrows = -(-n // ncols)
        w, h = panel_size if panel_size is not None else grid_panel_size(items[0]["mdp"])
        _, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows),
                               layout="constrained", squeeze=False)
        for ax in axes.flat[n:]:
            ax.set_visible(False)
    axes = np.asarray(axes, dtype=object).ravel()
    if len(axes) < n:
        raise ValueError(f"{n} panels but only {len(axes)} axes")
    if shared_scale and "vmin" not in heatmap_kw and "vmax" not in heatmap_kw:
        span = max(
            float(np.nanmax(np.abs(it["mdp"].as_grid(it["V"], terminal_rewards=True))))
            for it in items
        ) or 1.0
        heatmap_kw = {**heatmap_kw, "vmin": -span, "vmax": span}
    for ax, it in zip(axes, items, strict=False):
        value_heatmap(it["mdp"], it["V"], it.get("pi"), ax=ax, title=it.get("title"),
                      **heatmap_kw)
    if suptitle:
        axes[0].figure.suptitle(suptitle)
    return axes[:n]


def grid_panel_size(mdp, width: float = 3.6) -> tuple[float, float]:
    """Inches ``(width, height)`` for one heatmap panel of ``mdp``'s grid: the cells square,
    with room for the title and the axis labels."""
    cell = (width - 0.7) / mdp.ncol
    return width, cell * mdp.nrow + 1.0


def _panel_item(p) -> dict:
    if isinstance(p, Mapping):
        if "mdp" not in p or "V" not in p:
            raise ValueError("a panel mapping needs the keys 'mdp' and 'V'")
        return dict(p)
    p = tuple(p)
    if not 2 <= len(p) <= 4:
        raise ValueError("a panel tuple is (mdp, V), (mdp, V, pi) or (mdp, V, pi, title)")
    return dict(zip(("mdp", "V", "pi", "title"), p, strict=False))


# -------------------------------------------------------------------------------------------
# convergence and learning curves
# -------------------------------------------------------------------------------------------
def convergence(
    deltas,
    *,
    ax: Axes | None = None,
    gamma: float | None = None,
    threshold: float | None = None,
    label: str | None = None,
    colour=None,
) -> Axes:
    r"""The residual :math:`\|V_{k+1} - V_k\|_\infty` of each sweep, on a log scale.

    Parameters
    ----------
    deltas : sequence of float
        One residual per sweep (``info["deltas"]`` of :func:`rl101.dp.value_iteration`);
        sweep ``k = 1, 2, ...``. Exact zeros (a finite-horizon problem solved exactly) are
        not drawn.
    gamma : float, optional
        Draw the contraction's reference slope :math:`\delta_1 \gamma^{k-1}` (dashed), where
        :math:`\delta_1` is the first residual.
    threshold : float, optional
        Draw the stopping threshold :math:`\epsilon (1 - \gamma) / (2 \gamma)` (dotted).
    label : str, optional
        Legend entry of the curve (the reference lines share its colour).

    Returns
    -------
    Axes
    """
    d = np.asarray(deltas, dtype=float).ravel()
    if d.size == 0:
        raise ValueError("deltas is empty")
    ax = _new_ax(ax, (6.0, 3.8))
    k = np.arange(1, d.size + 1)
    shown = np.where(d > 0, d, np.nan)
    (line,) = ax.semilogy(k, shown, marker="o" if d.size <= 40 else None, markersize=3,
                          label=label, color=colour)
    colour = line.get_color()
    if gamma is not None and 0 < gamma < 1 and np.isfinite(shown[0]):
        ax.semilogy(k, shown[0] * gamma ** (k - 1.0), linestyle="--", color=colour, alpha=0.6,
                    label=f"slope $\\gamma^{{k}}$, γ = {gamma:g}")
    if threshold is not None and np.isfinite(threshold):
        ax.axhline(threshold, linestyle=":", color=colour, linewidth=1.5,
                   label=f"stop threshold {threshold:.2g}")
    ax.set_xlabel("sweep $k$")
    ax.set_ylabel(r"$\|V_{k+1} - V_k\|_\infty$")
    if not ax.get_title():
        ax.set_title("Value iteration: change per sweep")
    if label or gamma is not None or threshold is not None:
        ax.legend(fontsize="small")
    return ax


def learning_curves(
    returns,
    *,
    ax: Axes | None = None,
    label: str | None = None,
    smooth: int = 1,
    band: str = "percentile",
    percentiles: tuple[float, float] = (10, 90),
    colour=None,
    x=None,
    xlabel: str = "episode",
    ylabel: str = "return",
    title: str | None = None,
) -> Axes:
    r"""The mean learning curve over independent runs, with a shaded band for the spread.

    Parameters
    ----------
    returns : array (n_runs, n_episodes), or (n_episodes,) for one run
        One row per run (e.g. ``Learned.history[:, 0]`` of each seed).
    smooth : int
        Moving-average window applied to each run before averaging (1: none); the curve
        then starts at episode ``smooth``.
    band : {"percentile", "std", None}
        Spread over runs: the ``percentiles`` (default 10-90 %), or the mean
        :math:`\pm` one standard deviation, or none.
    x : array (n_episodes,), optional
        Abscissae (default: episodes 1, 2, ...).

    Returns
    -------
    Axes
    """
    y = np.asarray(returns, dtype=float)
    if y.ndim == 1:
        y = y[None, :]
    if y.ndim != 2 or y.shape[1] == 0:
        raise ValueError(f"returns must have shape (n_runs, n_episodes); got {y.shape}")
    smooth = int(smooth)
    if not 1 <= smooth <= y.shape[1]:
        raise ValueError(f"smooth must lie in 1..{y.shape[1]}; got {smooth}")
    xs = np.arange(1, y.shape[1] + 1) if x is None else np.asarray(x, dtype=float)
    if xs.shape != (y.shape[1],):
        raise ValueError(f"x must have shape ({y.shape[1]},); got {xs.shape}")
    if smooth > 1:
        c = np.cumsum(np.pad(y, ((0, 0), (1, 0))), axis=1)
        y = (c[:, smooth:] - c[:, :-smooth]) / smooth
        xs = xs[smooth - 1:]
    ax = _new_ax(ax, (6.0, 3.8))
    mean = y.mean(axis=0)
    (line,) = ax.plot(xs, mean, label=label, color=colour)
    if y.shape[0] > 1 and band is not None:
        if band == "percentile":
            lo, hi = np.percentile(y, percentiles, axis=0)
        elif band == "std":
            sd = y.std(axis=0)
            lo, hi = mean - sd, mean + sd
        else:
            raise ValueError(f"band must be 'percentile', 'std' or None; got {band!r}")
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title is not None:
        ax.set_title(title)
    elif not ax.get_title():
        what = f"mean of {y.shape[0]} runs" if y.shape[0] > 1 else "one run"
        if y.shape[0] > 1 and band == "percentile":
            what += f", {percentiles[0]:g}-{percentiles[1]:g} % band"
        elif y.shape[0] > 1 and band == "std":
            what += ", ± 1 std"
        ax.set_title(f"Learning curve ({what})")
    if label:
        ax.legend(fontsize="small")
    return ax


def action_values(
    Q,
    *,
    ax: Axes | None = None,
    x=None,
    actions: Sequence[str] | None = None,
    xlabel: str = "state",
    ylabel: str = "$Q(s, a)$",
    title: str | None = None,
) -> Axes:
    r"""Action values :math:`Q(s, a)` along the states, one line per action.

    Where the lines cross, the greedy action changes (in "21 with a dice": the score at
    which stopping starts to beat rolling).

    Parameters
    ----------
    Q : array (S, A)
        E.g. ``rl101.dp.q_from_v(mdp, V)``; pass the rows to show (``Q[:21]``).
    x : array (S,), optional
        Abscissae of the states (default 0, 1, ...).
    actions : sequence of str, optional
        Legend labels (default ``a = 0, 1, ...``).

    Returns
    -------
    Axes
    """
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2:
        raise ValueError(f"Q must have shape (S, A); got {Q.shape}")
    S, A = Q.shape
    xs = np.arange(S) if x is None else np.asarray(x, dtype=float)
    if xs.shape != (S,):
        raise ValueError(f"x must have shape ({S},); got {xs.shape}")
    names = [f"a = {a}" for a in range(A)] if actions is None else [str(a) for a in actions]
    if len(names) != A:
        raise ValueError(f"{len(names)} action labels for {A} actions")
    ax = _new_ax(ax, (6.0, 3.8))
    markers = "osD^v<>"
    for a in range(A):
        ax.plot(xs, Q[:, a], marker=markers[a % len(markers)], markersize=4, label=names[a])
    if np.all(xs == np.round(xs)):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title("Action values" if title is None else title)
    ax.legend(fontsize="small")
    return ax


# -------------------------------------------------------------------------------------------
# small MDPs as graphs
# -------------------------------------------------------------------------------------------
def mdp_graph(
    mdp: MDP,
    *,
    ax: Axes | None = None,
    pos=None,
    pi=None,
    title: str | None = None,
    max_states: int = 6,
    fontsize: float = 9,
) -> Axes:
    r"""A small MDP as a graph: states as circles, transitions as curved labelled arrows.

    Every transition :math:`x \xrightarrow{a} x'` with :math:`P(x, a, x') > 0` is an arrow
    labelled ``"a (p, r)"`` with its probability and reward :math:`R(x, a, x')`; actions
    sharing an arrow are stacked in one label, self-transitions are loops. Terminal states are
    double circles and their (absorbing) loops are not drawn.

    Parameters
    ----------
    mdp : MDP
        At most ``max_states`` states (a bigger graph is unreadable).
    pos : array (S, 2) or mapping state -> (x, y), optional
        Node positions; default: on a circle, state 0 at the top, clockwise.
    pi : array (S,) of ints, or (S, A), optional
        Highlight the arrows this policy uses (thick, coloured).
    title : str, optional

    Returns
    -------
    Axes
    """
    S, A = mdp.shape
    if S > max_states:
        raise ValueError(f"mdp_graph draws small MDPs (at most {max_states} states); got {S}")
    P, R = mdp.dense_P(), mdp.dense_R()
    if pos is None:
        angles = np.pi / 2 - 2 * np.pi * np.arange(S) / S
        xy = np.c_[np.cos(angles), np.sin(angles)] if S > 1 else np.zeros((1, 2))
    elif isinstance(pos, Mapping):
        xy = np.array([pos[s] for s in range(S)], dtype=float)
    else:
        xy = np.asarray(pos, dtype=float)
    if xy.shape != (S, 2):
        raise ValueError(f"pos must give (x, y) for each of the {S} states; got shape {xy.shape}")
    used = np.zeros((S, A), dtype=bool)
    if pi is not None:
        used = as_policy_matrix(pi, S, A) > 0

    ax = _new_ax(ax, (6.0, 5.0))
    ax.set_aspect("equal")
    ax.axis("off")
    extent = max(float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1])), 1.0)
    radius = 0.13 * extent
    centre = xy.mean(axis=0)
    highlight = "C3"

    for s in range(S):
        ax.add_patch(Circle(xy[s], radius, facecolor="#dbe9f6", edgecolor="black",
                            linewidth=1.5, zorder=3))
        if mdp.terminal[s]:
            ax.add_patch(Circle(xy[s], 0.8 * radius, fill=False, edgecolor="black",
                                linewidth=1.2, zorder=4))
        ax.text(*xy[s], str(mdp.states[s]), ha="center", va="center",
                fontsize=fontsize + 3, zorder=5)

    for s in range(S):
        if mdp.terminal[s]:
            continue
        for s2 in range(S):
            acts = np.flatnonzero(P[s, :, s2] > 0)
            if acts.size == 0:
                continue
            lines = [f"{mdp.actions[a]} ({P[s, a, s2]:.2g}, {R[s, a, s2]:.3g})" for a in acts]
            text = "\n".join(lines)
            bold = bool(used[s, acts].any())
            style = dict(color=highlight if bold else "black", linewidth=2.4 if bold else 1.2)
            if s2 == s:
                _self_loop(ax, xy[s], xy[s] - centre, radius, text, style, fontsize)
            else:
                _curved_edge(ax, xy[s], xy[s2], radius, text, style, fontsize)

    pad = radius * 4.5
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_title("transitions labelled 'action (p, r)'" if title is None else title)
    return ax


def _label(ax: Axes, at, text: str, colour: str, fontsize: float) -> None:
    ax.text(*at, text, ha="center", va="center", fontsize=fontsize, color=colour, zorder=6,
            bbox=dict(boxstyle="round,pad=0.2", facecolor="white", edgecolor="none",
                      alpha=0.85))


def _curved_edge(ax: Axes, p0, p1, radius: float, text: str, style: dict,
                 fontsize: float, rad: float = 0.22) -> None:
    """An arc3 arrow from node ``p0`` to node ``p1``, bending to its right, labelled at its
    middle; arrows in both directions between two nodes bend apart."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    dx, dy = p1 - p0
    control = (p0 + p1) / 2 + rad * np.array([dy, -dx])
    start = p0 + radius * (control - p0) / np.linalg.norm(control - p0)
    end = p1 + radius * (control - p1) / np.linalg.norm(control - p1)
    ax.annotate("", xy=end, xytext=start, zorder=2, arrowprops=dict(
        arrowstyle="-|>", connectionstyle=f"arc3,rad={rad}", shrinkA=0, shrinkB=0,
        mutation_scale=15, **style))
    ex, ey = end - start
    middle = (start + end) / 2 + 0.5 * rad * np.array([ey, -ex])  # the Bezier's midpoint
    _label(ax, middle, text, style["color"], fontsize)


def _self_loop(ax: Axes, p, outward, radius: float, text: str, style: dict,
               fontsize: float) -> None:
    """A loop on node ``p``, on its side facing away from the graph's centre."""
    p = np.asarray(p, float)
    norm = np.linalg.norm(outward)
    d = np.asarray(outward, float) / norm if norm > 1e-12 else np.array([0.0, 1.0])
    half = np.deg2rad(45)

    def rot(v, t):
        return np.array([np.cos(t) * v[0] - np.sin(t) * v[1],
                         np.sin(t) * v[0] + np.cos(t) * v[1]])

    start, end = p + radius * rot(d, half), p + radius * rot(d, -half)
    rad = -2.6  # bulge outward: the Bezier's midpoint is mid + rad/2 * (dy, -dx)
    ax.annotate("", xy=end, xytext=start, zorder=2, arrowprops=dict(
        arrowstyle="-|>", connectionstyle=f"arc3,rad={rad}", shrinkA=0, shrinkB=0,
        mutation_scale=13, **style))
    ex, ey = end - start
    top = (start + end) / 2 + 0.5 * rad * np.array([ey, -ex])
    # the label sits beyond the loop, aligned so that its box grows away from the node
    ha = "left" if d[0] > 0.35 else "right" if d[0] < -0.35 else "center"
    va = "bottom" if d[1] > 0.35 else "top" if d[1] < -0.35 else "center"
    at = top + d * radius * 0.25
    ax.text(*at, text, ha=ha, va=va, fontsize=fontsize, color=style["color"], zorder=6,
            bbox=dict(boxstyle="round,pad=0.2", facecolor="white", edgecolor="none",
                      alpha=0.85))


# -- backup diagrams -------------------------------------------------------------------------
#: The backups :func:`backup_diagram` draws: for each, the levels below the root (``"x"`` a
#: state, ``"a"`` an action), how many children a node has at each level (``None``: all of
#: them, a full expectation; ``1``: one sample), the levels whose branches are maximised over
#: (an arc, as in Sutton & Barto's figures), and a caption.
BACKUPS: Mapping[str, dict] = {
    "v_pi": dict(levels="xax", samples=(None, None), max=(), terminal=False,
                 caption=r"$V^\pi$: iterative policy evaluation"),
    "q_pi": dict(levels="axa", samples=(None, None), max=(), terminal=False,
                 caption=r"$Q^\pi$: Q-policy evaluation"),
    "v_star": dict(levels="xax", samples=(None, None), max=(0,), terminal=False,
                   caption=r"$V^*$: value iteration"),
    "q_star": dict(levels="axa", samples=(None, None), max=(1,), terminal=False,
                   caption=r"$Q^*$: Q-value iteration"),
    "td0": dict(levels="xax", samples=(1, 1), max=(), terminal=False,
                caption="TD(0)"),
    "sarsa": dict(levels="axa", samples=(1, 1), max=(), terminal=False,
                  caption="SARSA"),
    "expected_sarsa": dict(levels="axa", samples=(1, None), max=(), terminal=False,
                           caption="expected SARSA"),
    "q_learning": dict(levels="axa", samples=(1, None), max=(1,), terminal=False,
                       caption="Q-learning"),
    "mc": dict(levels="xaxaxax", samples=(1, 1, 1, 1, 1, 1), max=(), terminal=True,
               caption="Monte Carlo"),
}


def backup_diagram(kind: str, *, ax: Axes | None = None, branching: int = 3,
                   title: str | None = None, fontsize: float = 10) -> Axes:
    r"""A backup diagram (Sutton & Barto, sections 3.5 and 6.1-6.6): what one update looks at.

    Open circles are states, solid dots actions; the root (top) is what the update changes.
    A node with ``branching`` children is an expectation over all of them (a full backup,
    dynamic programming), a node with one child a *sample* (a learning method); an arc across
    the branches of a node is a maximum. ``kind`` is one of :data:`BACKUPS`:

    ========================  =====================================================
    ``"v_pi"``, ``"q_pi"``    Bellman expectation backups (policy evaluation)
    ``"v_star"``, ``"q_star"`` Bellman optimality backups (value iteration)
    ``"td0"``, ``"sarsa"``    one sampled step
    ``"expected_sarsa"``      a sampled step, then the expectation over :math:`\pi`
    ``"q_learning"``          a sampled step, then the maximum over the actions
    ``"mc"``                  a sampled episode down to a terminal state (a square)
    ========================  =====================================================

    Returns the Axes, titled with the backup's name; nothing is computed.
    """
    if kind not in BACKUPS:
        raise ValueError(f"unknown backup {kind!r}; expected one of {sorted(BACKUPS)}")
    if int(branching) < 2:
        raise ValueError(f"branching must be at least 2, got {branching}")
    from matplotlib.patches import Arc

    spec = BACKUPS[kind]
    levels, samples = spec["levels"], spec["samples"]
    depth = len(levels) - 1
    ax = _new_ax(ax, (2.2, 0.6 * depth + 0.9))
    r_state, r_action = 0.16, 0.07
    # positions: the leaves evenly spaced, every node centred over its descendants
    counts = [1]
    for lev in range(depth):
        counts.append(counts[-1] * (samples[lev] or branching))
    leaves = (np.arange(counts[-1]) - (counts[-1] - 1) / 2) * 0.42
    nodes = []
    for lev in range(depth + 1):
        block = counts[-1] // counts[lev]
        nodes.append([(float(leaves[j * block:(j + 1) * block].mean()), -float(lev))
                      for j in range(counts[lev])])
    # edges first, then the nodes over them
    for lev in range(depth):
        n = samples[lev] or branching
        for i, (x0, y0) in enumerate(nodes[lev]):
            children = nodes[lev + 1][i * n:(i + 1) * n]
            for x1, y1 in children:
                ax.plot([x0, x1], [y0, y1], color="black", linewidth=1.1, zorder=1)
            if lev in spec["max"] and len(children) > 1:
                # from the leftmost branch to the rightmost, counter-clockwise, below the node
                left = np.degrees(np.arctan2(children[0][1] - y0, children[0][0] - x0))
                right = np.degrees(np.arctan2(children[-1][1] - y0, children[-1][0] - x0))
                ax.add_patch(Arc((x0, y0), 0.6, 0.6, theta1=left % 360, theta2=right % 360,
                                 color="black", linewidth=1.1, zorder=1))
    for lev, row in enumerate(nodes):
        kind_here = levels[lev]
        last = lev == depth
        for x, y in row:
            if kind_here == "x" and last and spec["terminal"]:
                ax.add_patch(Rectangle((x - 0.13, y - 0.13), 0.26, 0.26, facecolor="#b0b0b0",
                                       edgecolor="black", zorder=2))
            elif kind_here == "x":
                ax.add_patch(Circle((x, y), r_state, facecolor="white", edgecolor="black",
                                    linewidth=1.2, zorder=2))
            else:
                ax.add_patch(Circle((x, y), r_action, facecolor="black", zorder=2))
    half = max(abs(x) for row in nodes for x, _ in row) + 0.4
    ax.set_xlim(-max(half, 0.9), max(half, 0.9))
    ax.set_ylim(-depth - 0.35, 0.35)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(spec["caption"] if title is None else title, fontsize=fontsize)
    return ax
