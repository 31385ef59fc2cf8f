"""Figures of a population evaluation (matplotlib, Agg backend: no display needed).

Each function takes plain data (:mod:`rllib_sipo.evaluation.rollouts` objects or arrays), returns the
``matplotlib.figure.Figure`` and, given ``path``, also saves it as PNG. Figures are built with the
object-oriented API on an Agg canvas (``Figure`` + ``FigureCanvasAgg``), not with ``pyplot``: no
global backend is switched, no figure is kept open by pyplot, and nothing pops up in a notebook
unless asked: :func:`as_image` wraps a figure (or a PNG file) so that Jupyter shows it. One colour per
policy everywhere (:func:`policy_color`), so policy ``j``'s trajectories, its row of the diversity
matrix and the ``lambda_j``/``D_j`` curves of later policies against its archive share a colour.

- :func:`plot_trajectories`: trajectories over the navigation arena with the landmarks (Sec. 4.1).
- :func:`plot_visitation_heatmaps`: state-visitation heatmaps per policy (like paper Fig. 5).
- :func:`plot_diversity_matrix`: pairwise state-based diversity matrices as annotated heatmaps.
- :func:`plot_learning_curves`: return, every ``lambda_j`` and every ``D_j`` against ``delta``, over the
  population's cumulative env steps (one shaded segment per policy).
- :func:`plot_grid_trajectories`: grid-world trajectories (Fig. 3 / Fig. 9), for the measures notebook.
"""

from __future__ import annotations

import io
import os
from typing import Dict, List, Optional, Sequence, Union

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from rllib_sipo.archives import storage

DPI = 120
HEATMAP_BINS = 40
"""Bins per axis of the visitation heatmaps of continuous arenas (0.05 per bin on [-1, 1])."""
_PALETTE = matplotlib.colormaps["tab10"].colors
_OUTLINE = [patheffects.withStroke(linewidth=2.5, foreground="white")]


def policy_color(policy: int):
    """The colour of policy ``policy`` (1-based) in every figure."""
    return _PALETTE[(policy - 1) % len(_PALETTE)]


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize, layout: Optional[str] = None, **kwargs):
    """``pyplot.subplots`` without pyplot: a Figure on its own Agg canvas."""
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def _finish(fig, path: Optional[str]):
    """Saves ``fig`` to ``path`` (format from its extension) atomically, as every file of a run directory."""
    if path is not None:
        buffer = io.BytesIO()
        extension = os.path.splitext(str(path))[1].lstrip(".").lower() or "png"
        fig.savefig(buffer, format=extension, dpi=DPI, bbox_inches="tight")
        storage.write_bytes_atomic(str(path), buffer.getvalue())
    return fig


def png_bytes(fig: Figure) -> bytes:
    """The figure rendered as PNG (what the report writes)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight")
    return buffer.getvalue()


class Image:
    """A PNG that Jupyter displays (``_repr_png_``); from :func:`as_image`."""

    def __init__(self, data: bytes):
        self.data = data

    def _repr_png_(self) -> bytes:
        return self.data

    def __repr__(self) -> str:
        return f"<rllib_sipo.evaluation.plots.Image: {len(self.data)} bytes of PNG>"


def as_image(figure_or_path: Union[Figure, str]) -> Image:
    """A figure, or the path of a PNG file (e.g. one of the report's), as an :class:`Image` for notebooks."""
    if isinstance(figure_or_path, Figure):
        return Image(png_bytes(figure_or_path))
    with open(figure_or_path, "rb") as handle:
        return Image(handle.read())


def _draw_landmarks(ax, layout, *, labels: bool = True) -> None:
    """Landmarks as grey discs of their radius, and a dashed circle at the touch distance (agent radius +
    landmark radius): the agent's centre ends an episode on that circle."""
    if not layout or not layout.landmark_positions:
        return
    radius = layout.landmark_size or 0.05
    touch = radius + (layout.agent_size or 0.0)
    for index, (x, y) in enumerate(layout.landmark_positions):
        ax.add_patch(Circle((x, y), radius, facecolor="0.85", edgecolor="black", linewidth=1.2, zorder=1))
        if touch > radius:
            ax.add_patch(Circle((x, y), touch, fill=False, edgecolor="0.45", linestyle="--", linewidth=0.9, zorder=1))
        if labels:
            ax.annotate(f"L{index}", (x, y), ha="center", va="center", fontsize=9, fontweight="bold", zorder=5)


def _arena(ax, layout) -> None:
    bounds = layout.bounds if layout and layout.bounds else None
    if bounds:
        ax.set_xlim(*bounds[0])
        ax.set_ylim(*bounds[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def _landmark_summary(rollouts) -> str:
    counts = rollouts.landmark_counts()
    if not counts:
        return ""
    from rllib_sipo.evaluation.rollouts import landmark_label_text

    parts = [f"{landmark_label_text(k)} {v}/{rollouts.num_episodes}" for k, v in counts.items()]
    return ": " + ", ".join(parts)


def plot_trajectories(evaluation, path: Optional[str] = None, *, title: Optional[str] = None):
    """Every evaluation episode of every policy as a line over the arena (one colour per policy).

    Landmarks are grey circles labelled ``L<index>`` (their true radius); a black square marks the
    start, a cross each episode's final position. The legend says how often each policy reached
    which landmark.
    """
    layout = evaluation.layout
    fig, ax = _subplots(figsize=(6.4, 6.4))
    _draw_landmarks(ax, layout)
    handles = []
    for rollouts in evaluation.rollouts:
        color = policy_color(rollouts.policy)
        for positions in rollouts.positions or []:
            for agent in range(positions.shape[1]):
                xy = positions[:, agent]
                ax.plot(xy[:, 0], xy[:, 1], color=color, alpha=0.55, linewidth=1.4, zorder=3)
                ax.plot(xy[-1, 0], xy[-1, 1], marker="x", color=color, markersize=7, mew=2, zorder=4)
                ax.plot(xy[0, 0], xy[0, 1], marker="s", color="black", markersize=5, zorder=4)
        handles.append(
            Line2D([], [], color=color, linewidth=2.5, label=f"policy {rollouts.policy}{_landmark_summary(rollouts)}")
        )
    handles.append(Line2D([], [], color="black", marker="s", linestyle="", label="start"))
    handles.append(Line2D([], [], color="0.3", marker="x", mew=2, linestyle="", label="final position (agent centre)"))
    if layout.landmark_positions:
        handles.append(Line2D([], [], color="0.45", linestyle="--", label="touch distance (agent + landmark radius)"))
    _arena(ax, layout)
    mode = "sampled actions" if evaluation.explore else "greedy actions"
    ax.set_title(title or f"{layout.env_id}: {evaluation.episodes} episodes per policy ({mode})")
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=1, fontsize=9, frameon=False)
    ax.grid(alpha=0.25)
    return _finish(fig, path)


def _histogram_edges(layout, points: np.ndarray, bins: int):
    if layout and layout.grid_size:
        edges = np.arange(layout.grid_size + 1) - 0.5
        return edges, edges
    if layout and layout.bounds:
        return (np.linspace(*layout.bounds[0], bins + 1), np.linspace(*layout.bounds[1], bins + 1))
    low, high = points.min(axis=0), points.max(axis=0)
    pad = np.where(high > low, 0.02 * (high - low), 0.5)
    return np.linspace(low[0] - pad[0], high[0] + pad[0], bins + 1), np.linspace(
        low[1] - pad[1], high[1] + pad[1], bins + 1
    )


def visitation_points(rollouts) -> Optional[np.ndarray]:
    """Every visited position (all agents, start included) of a policy, ``(n, 2)``; the first two
    diversity features when the env reports no positions; None when there are fewer than two."""
    if rollouts.positions:
        return np.concatenate([p.reshape(-1, 2) for p in rollouts.positions])
    features = np.concatenate(rollouts.features)
    return features[:, :2] if features.shape[1] >= 2 else None


def plot_visitation_heatmaps(evaluation, path: Optional[str] = None, *, bins: int = HEATMAP_BINS):
    """One heatmap per policy of the fraction of visited states per bin (paper Fig. 5 style).

    Bins: the grid cells in GridWorld, ``bins x bins`` over the arena otherwise. A shared logarithmic
    colour scale (empty bins white) keeps rarely and often visited regions both visible and makes
    panels comparable. Landmarks are drawn as outlines.
    """
    layout = evaluation.layout
    points = [visitation_points(r) for r in evaluation.rollouts]
    if any(p is None for p in points):
        raise ValueError(
            "plot_visitation_heatmaps: the env reports no positions and the diversity features have "
            "fewer than 2 dimensions; there is nothing 2-D to draw."
        )
    x_edges, y_edges = _histogram_edges(layout, np.concatenate(points), bins)
    histograms = []
    for p in points:
        counts, _, _ = np.histogram2d(p[:, 0], p[:, 1], bins=[x_edges, y_edges])
        histograms.append(counts / max(len(p), 1))
    positive = np.concatenate([h[h > 0] for h in histograms])
    norm = (
        LogNorm(vmin=positive.min(), vmax=positive.max()) if positive.size and positive.min() < positive.max() else None
    )
    count = len(histograms)
    columns = min(count, 4)
    rows = int(np.ceil(count / columns))
    fig, axes = _subplots(
        rows,
        columns,
        figsize=(4.0 * columns + 1.2, 4.3 * rows),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    image = None
    for k, (ax, rollouts, histogram) in enumerate(zip(axes.flat, evaluation.rollouts, histograms)):
        masked = np.ma.masked_where(histogram.T <= 0, histogram.T)
        image = ax.pcolormesh(x_edges, y_edges, masked, cmap="viridis", norm=norm, shading="flat")
        if layout and layout.landmark_positions:
            for index, (x, y) in enumerate(layout.landmark_positions):
                ax.add_patch(Circle((x, y), layout.landmark_size or 0.05, fill=False, edgecolor="red", linewidth=1.2))
                ax.annotate(
                    f"L{index}", (x, y), ha="center", va="center", fontsize=8, color="red", path_effects=_OUTLINE
                )
        ax.set_xlim(x_edges[0], x_edges[-1])
        ax.set_ylim(y_edges[0], y_edges[-1])
        ax.set_aspect("equal")
        ax.set_title(
            f"policy {rollouts.policy}{_landmark_summary(rollouts)}", color=policy_color(rollouts.policy), fontsize=10
        )
        ax.set_xlabel("x")
        if k % columns == 0:
            ax.set_ylabel("y")
    for ax in list(axes.flat)[count:]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.85, label="fraction of visited states")
    source = "agent positions" if evaluation.rollouts[0].positions else "first two diversity features"
    fig.suptitle(f"State visitation ({source}), {evaluation.episodes} episodes per policy")
    return _finish(fig, path)


def plot_diversity_matrix(
    matrices: Dict[str, np.ndarray],
    policies: Sequence[int],
    path: Optional[str] = None,
    *,
    suptitle: Optional[str] = None,
    colorbar_label: str = "distance (feature units)",
):
    """Each ``{title: (M, M) matrix}`` as an annotated heatmap, rows and columns labelled by policy."""
    count = len(matrices)
    size = max(3.2, 0.9 * len(policies) + 1.8)
    fig, axes = _subplots(
        1, count, figsize=(size * count + 0.8 * count, size + 0.4), squeeze=False, layout="constrained"
    )
    labels = [f"π{p}" for p in policies]
    for ax, (title, matrix) in zip(axes.flat, matrices.items()):
        matrix = np.asarray(matrix, dtype=float)
        image = ax.imshow(matrix, cmap="magma", vmin=0.0, vmax=max(float(matrix.max()), 1e-12))
        threshold = matrix.max() * 0.6
        for i in range(matrix.shape[0]):
            for j in range(matrix.shape[1]):
                ax.text(
                    j,
                    i,
                    f"{matrix[i, j]:.3f}",
                    ha="center",
                    va="center",
                    fontsize=9,
                    color="black" if matrix[i, j] > threshold else "white",
                )
        ax.set_xticks(range(len(labels)), labels)
        ax.set_yticks(range(len(labels)), labels)
        for tick, policy in zip(ax.get_xticklabels(), policies):
            tick.set_color(policy_color(policy))
        for tick, policy in zip(ax.get_yticklabels(), policies):
            tick.set_color(policy_color(policy))
        ax.set_title(title, fontsize=10)
        fig.colorbar(image, ax=ax, shrink=0.8, label=colorbar_label)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return _finish(fig, path)


def plot_learning_curves(curves, path: Optional[str] = None, *, delta: Optional[float] = None):
    """Training curves of every policy, one after another on the population's env-step axis.

    Panels: mean episode return; every multiplier ``lambda_j``; every measured diversity ``D_j`` with
    ``delta`` as a dashed horizontal line (the constraint is ``D_j >= delta``). The ``lambda_j`` and
    ``D_j`` lines take the colour of policy ``j`` (the archive they are measured against); policy
    ``i``'s segment of the axis is shaded and labelled ``π_i``. Policy 1 has no archives (plain
    PPO), so its ``lambda``/``D`` panels are empty there.
    """
    fig, axes = _subplots(3, 1, figsize=(10, 8.5), sharex=True)
    offset = 0.0
    deltas = set()
    for index, curve in enumerate(curves):
        steps = np.asarray([s if s is not None else np.nan for s in curve.env_steps], dtype=float)
        if not len(steps):
            continue
        x = offset + steps
        end = offset + np.nanmax(steps)
        color = policy_color(curve.policy)
        for ax in axes:
            ax.axvspan(offset, end, color=color, alpha=0.06, linewidth=0)
            if index:
                ax.axvline(offset, color="0.5", linewidth=0.8)
        axes[0].text(
            (offset + end) / 2,
            1.02,
            f"π{curve.policy}",
            transform=axes[0].get_xaxis_transform(),
            ha="center",
            va="bottom",
            color=color,
            fontweight="bold",
        )
        returns = np.asarray([r if r is not None else np.nan for r in curve.returns], dtype=float)
        axes[0].plot(x, returns, color=color, linewidth=1.8, marker=".", label=f"policy {curve.policy}")
        if not curve.lambdas:
            for ax in axes[1:]:
                ax.text(
                    (offset + end) / 2,
                    0.5,
                    "no archives\n(plain PPO)",
                    transform=ax.get_xaxis_transform(),
                    ha="center",
                    va="center",
                    color="0.45",
                    fontsize=9,
                )
        for panel, series, symbol in ((axes[1], curve.lambdas, r"\lambda"), (axes[2], curve.diversities, "D")):
            for key, values in series.items():
                j = int(key.rpartition("/")[2])
                values = np.asarray([v if v is not None else np.nan for v in values], dtype=float)
                module = key.rpartition("/")[0]
                panel.plot(
                    x,
                    values,
                    color=policy_color(j),
                    linewidth=1.6,
                    marker=".",
                    label=f"${symbol}_{{{j}}}${' (' + module + ')' if module else ''}",
                )
        if curve.delta is not None:
            deltas.add(curve.delta)
        offset = end
    if delta is not None:
        deltas.add(delta)
    for value in sorted(deltas):
        axes[2].axhline(value, color="black", linestyle="--", linewidth=1.2, label=rf"$\delta$ = {value:g}")
    axes[0].set_ylabel("episode return (mean)")
    axes[1].set_ylabel(r"multiplier $\lambda_j$")
    axes[2].set_ylabel(r"diversity $D_j$ (constraint $D_j \geq \delta$)")
    axes[2].set_xlabel("env steps (cumulative over the population)")
    for ax in axes:
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        if unique:
            ax.legend(unique.values(), unique.keys(), fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle(
        r"Learning curves per policy ($\lambda_j$, $D_j$: against archive $j$, coloured like policy $j$)", y=0.995
    )
    fig.tight_layout()
    return _finish(fig, path)


def plot_grid_trajectories(
    trajectories: Dict[str, np.ndarray], size: int, path: Optional[str] = None, *, title: Optional[str] = None
):
    """Grid-world trajectories ``{name: (T, 2) cells}`` drawn on the ``size x size`` grid (paper Fig. 3).

    Each path is offset slightly so overlapping segments stay visible; the start and goal cells are labelled.
    """
    fig, ax = _subplots(figsize=(4.8, 4.8))
    for k in range(size + 1):
        ax.axhline(k - 0.5, color="0.8", linewidth=0.8)
        ax.axvline(k - 0.5, color="0.8", linewidth=0.8)
    names = list(trajectories)
    for k, name in enumerate(names):
        cells = np.asarray(trajectories[name], dtype=float)
        shift = (k - (len(names) - 1) / 2) * 0.08
        ax.plot(
            cells[:, 0] + shift,
            cells[:, 1] + shift,
            marker="o",
            markersize=4,
            linewidth=2.2,
            color=_PALETTE[k % len(_PALETTE)],
            label=name,
        )
    ax.text(0, size - 1 + 0.32, "start", ha="center", va="center", fontsize=9, fontweight="bold")
    ax.text(size - 1, -0.32, "goal", ha="center", va="center", fontsize=9, fontweight="bold")
    ax.set_xlim(-0.5, size - 0.5)
    ax.set_ylim(-0.5, size - 0.5)
    ax.set_aspect("equal")
    ax.set_xticks(range(size))
    ax.set_yticks(range(size))
    ax.set_xlabel("x (column)")
    ax.set_ylabel("y (row)")
    ax.set_title(title or f"{size} x {size} grid world")
    ax.legend(fontsize=8, loc="upper right")
    return _finish(fig, path)


def plot_measure_bars(values: Dict[str, Dict[str, float]], path: Optional[str] = None, *, title: Optional[str] = None):
    """``{measure: {pair: value}}`` as grouped bars, each measure scaled by its largest finite value.

    For comparing measures of different units on one axis (the grid-world comparison of Table 2):
    what matters is which pair each measure rates farther apart. Infinite values are drawn at 1.05
    and labelled ``inf``.
    """
    measures = list(values)
    pairs: List[str] = list(dict.fromkeys(p for m in measures for p in values[m]))
    fig, ax = _subplots(figsize=(1.3 * len(measures) + 2, 3.8))
    width = 0.8 / max(len(pairs), 1)
    for k, pair in enumerate(pairs):
        heights, labels = [], []
        for measure in measures:
            finite = [v for v in values[measure].values() if np.isfinite(v)]
            scale = max(finite) if finite and max(finite) > 0 else 1.0
            value = values[measure].get(pair, np.nan)
            heights.append(1.05 if np.isinf(value) else value / scale)
            labels.append("inf" if np.isinf(value) else f"{value:.3g}")
        positions = np.arange(len(measures)) + (k - (len(pairs) - 1) / 2) * width
        bars = ax.bar(positions, heights, width=width, color=_PALETTE[k % len(_PALETTE)], label=pair)
        for bar, label in zip(bars, labels):
            ax.text(
                bar.get_x() + bar.get_width() / 2,
                bar.get_height() + 0.01,
                label,
                ha="center",
                va="bottom",
                fontsize=7,
                rotation=90,
            )
    ax.set_xticks(range(len(measures)), measures, rotation=20)
    ax.set_ylabel("value / largest value of the measure")
    ax.set_ylim(0, 1.35)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(title or "Diversity measures (values on the bars)")
    fig.tight_layout()
    return _finish(fig, path)
