"""Figures in the papers' style, drawn from trajectories with matplotlib (Agg, no screen).

Each function takes ``runs``, a mapping label -> trajectory arrays (see
:mod:`qpvfs.simulate`), and returns a :class:`matplotlib.figure.Figure`; :data:`FIGURES`
maps the names used in comparison files to them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

__all__ = [
    "FIGURES",
    "acceleration_figure",
    "activation_figure",
    "error_figure",
    "image_figure",
    "secondary_figure",
    "sweep_figure",
    "velocity_figure",
]

Runs = Mapping[str, Mapping[str, np.ndarray]]


def _span(runs: Runs) -> int:
    """Iterations worth plotting: until every run that gets there has ||e|| below 1e-3 of
    its start (the whole horizon when none does)."""
    reached, horizon = [], 1
    for traj in runs.values():
        norm = np.linalg.norm(np.asarray(traj["e"]), axis=1)
        horizon = max(horizon, norm.size)
        below = np.flatnonzero(norm < 1e-3 * norm[0]) if norm.size else []
        if len(below):
            reached.append(int(below[0]) + 1)
    return max(reached) if reached else horizon


def _legend_outside(ax) -> None:
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))


def _grid(count: int, width: float = 4.0, height: float = 3.0):
    cols = min(count, 3)
    rows = -(-count // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes.flat


def image_figure(runs: Runs, bounds, eps) -> Figure:
    """Image-point trajectories (normalised x, y), one panel per run, border and buffer drawn.

    Circles mark the start, crosses the desired positions; the dashed rectangle is the inner
    edge of the activation buffer of eq. (48).
    """
    x_min, x_max, y_min, y_max = bounds
    eps_x, eps_y = eps
    fig, axes = _grid(len(runs), 3.6, 3.0)
    for ax, (label, traj) in zip(axes, runs.items()):
        s, e = np.asarray(traj["s"]), np.asarray(traj["e"])
        s_star = s[0] - e[0]
        ax.add_patch(Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False, lw=1.2, color="k"))
        ax.add_patch(
            Rectangle((x_min + eps_x, y_min + eps_y), x_max - x_min - 2 * eps_x, y_max - y_min - 2 * eps_y,
                      fill=False, lw=0.8, ls="--", color="0.5")
        )
        for p in range(s.shape[1] // 2):
            line, = ax.plot(s[:, 2 * p], s[:, 2 * p + 1], lw=1.0)
            ax.plot(s[0, 2 * p], s[0, 2 * p + 1], "o", ms=4, color=line.get_color())
            ax.plot(s_star[2 * p], s_star[2 * p + 1], "x", ms=6, color=line.get_color())
        ax.set_title(label, fontsize=9)
        ax.set_aspect("equal")
        ax.invert_yaxis()  # image convention: y grows downwards
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    fig.tight_layout()
    return fig


def velocity_figure(runs: Runs) -> Figure:
    """Camera velocity components per run: translation (cm/s) and rotation (deg/s)."""
    fig, axes = _grid(len(runs), 4.2, 2.8)
    span = _span(runs)
    for ax, (label, traj) in zip(axes, runs.items()):
        v = np.asarray(traj["v"] if "v" in traj else traj["qdot"])[:span]
        t = np.asarray(traj["t"])[:span]
        names = ("vx", "vy", "vz")
        for c in range(3):
            ax.plot(t, 100.0 * v[:, c], lw=1.0, label=f"{names[c]} (cm/s)")
        if v.shape[1] >= 6:
            for c, name in zip(range(3, 6), ("wx", "wy", "wz")):
                ax.plot(t, np.degrees(v[:, c]), lw=1.0, ls="--", label=f"{name} (deg/s)")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return fig


def _overlay(runs: Runs, ylabel: str, series, log: bool = False) -> Figure:
    """One curve per run of ``series(traj) -> (x, y)`` against the iteration."""
    fig, ax = plt.subplots(figsize=(8.5, 3.2))
    for label, traj in runs.items():
        x, y = series(traj)
        (ax.semilogy if log else ax.plot)(x, y, lw=1.0, label=label)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    _legend_outside(ax)
    fig.tight_layout()
    return fig


def acceleration_figure(runs: Runs) -> Figure:
    """||delta qdot|| / dt per iteration, every run overlaid, log scale, until convergence."""
    span = _span(runs)

    def series(traj):
        qdot, t = np.asarray(traj["qdot"])[:span], np.asarray(traj["t"])[:span]
        acc = np.linalg.norm(np.diff(qdot, axis=0), axis=1) / np.diff(t)
        return np.arange(1, len(t)), np.maximum(acc, 1e-12)

    return _overlay(runs, "||Δq̇|| / dt", series, log=True)


def error_figure(runs: Runs) -> Figure:
    """||e|| per iteration, every run overlaid, log scale."""

    def series(traj):
        norm = np.linalg.norm(np.asarray(traj["e"]), axis=1)
        return np.arange(norm.size), np.maximum(norm, 1e-12)

    return _overlay(runs, "||e||", series, log=True)


def activation_figure(runs: Runs) -> Figure:
    """The activation h of each image point (one curve per point), one panel per run."""
    fig, axes = _grid(len(runs), 4.2, 2.4)
    for ax, (label, traj) in zip(axes, runs.items()):
        h = np.asarray(traj["h"])
        for p in range(h.shape[1] // 2):
            ax.plot(h[:, 2 * p], lw=1.0, label=f"P{p + 1}")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("iteration")
        ax.legend(fontsize=6, ncol=4)
    fig.tight_layout()
    return fig


def secondary_figure(runs: Runs) -> Figure:
    """||part of qdot due to g|| / ||g|| per iteration, every run overlaid, until convergence."""
    span = _span(runs)

    def series(traj):
        sec = np.linalg.norm(np.asarray(traj["secondary"])[:span], axis=1)
        g = np.linalg.norm(np.asarray(traj["g"])[:span], axis=1) if "g" in traj else np.zeros_like(sec)
        return np.arange(sec.size), np.divide(sec, g, out=np.zeros_like(sec), where=g > 0)

    fig = _overlay(runs, "||P g|| / ||g||", series)
    fig.axes[0].set_ylim(-0.05, 1.05)
    return fig


def sweep_figure(sweeps: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> Figure:
    """Seed 000 Fig. 1: ||qdot(h) - qdot(h=1)|| as one row's h goes from 1 to 0.

    ``sweeps`` maps a label to (hs, qdots) from :func:`qpvfs.classify.activation_sweep`;
    left panel log-scale h, right panel linear h.
    """
    fig, (log_ax, lin_ax) = plt.subplots(1, 2, figsize=(10.0, 3.4))
    for label, (hs, qdots) in sweeps.items():
        hs, qdots = np.asarray(hs), np.asarray(qdots)
        gap = np.linalg.norm(qdots - qdots[0], axis=1)
        positive = hs > 0
        log_ax.semilogx(hs[positive], gap[positive], lw=1.0, label=label)
        lin_ax.plot(hs, gap, lw=1.0, label=label)
        lin_ax.plot(0.0, gap[~positive].max(initial=gap[-1]), "o", ms=3, color=lin_ax.lines[-1].get_color())
    for ax, scale in ((log_ax, "log"), (lin_ax, "linear")):
        ax.set_xlabel(f"h of the swept row ({scale} scale)")
        ax.set_ylabel("||q̇(h) - q̇(1)||")
    lin_ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


FIGURES: dict[str, Callable[..., Figure]] = {
    "image": image_figure,
    "velocity": velocity_figure,
    "acceleration": acceleration_figure,
    "error": error_figure,
    "activation": activation_figure,
    "secondary": secondary_figure,
}
