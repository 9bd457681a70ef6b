"""Figures draw what their captions say (checked on the artists, not on pixels)."""

import numpy as np
import pytest
from matplotlib.patches import Rectangle

from qpvfs.report.figures import acceleration_figure, image_figure, sweep_figure

BOUNDS, EPS = (-0.4, 0.4, -0.3, 0.3), (0.05, 0.05)


@pytest.fixture
def runs():
    t = np.arange(50) * 0.01
    s = np.column_stack([np.linspace(0.1, 0.0, 50), np.zeros(50), np.linspace(0.35, 0.2, 50), np.zeros(50)])
    e = s - s[-1]
    qdot = np.zeros((50, 6))
    qdot[30:, 0] = 1.0  # one jump of 1 at iteration 30
    return {"a": {"t": t, "s": s, "e": e + 1e-9, "qdot": qdot, "h": np.ones((50, 4))}}


def test_image_figure_draws_the_border_and_the_buffer(runs):
    ax = image_figure(runs, BOUNDS, EPS).axes[0]
    rectangles = [p for p in ax.patches if isinstance(p, Rectangle)]
    extents = sorted((r.get_x(), r.get_y(), r.get_width(), r.get_height()) for r in rectangles)
    np.testing.assert_allclose(extents, [(-0.4, -0.3, 0.8, 0.6), (-0.35, -0.25, 0.7, 0.5)])
    assert len(ax.lines) == 2 * 3  # per point: trajectory, start, desired


def test_acceleration_figure_shows_the_jump(runs):
    line = acceleration_figure(runs).axes[0].lines[0]
    assert line.get_ydata().max() == pytest.approx(1.0 / 0.01)
    assert line.get_xdata()[np.argmax(line.get_ydata())] == 30


def test_sweep_figure_has_log_and_linear_panels():
    hs = np.array([1.0, 0.1, 0.01, 0.0])
    fig = sweep_figure({"law": (hs, np.array([[0.0], [0.0], [0.0], [2.0]]))})
    log_ax, lin_ax = fig.axes
    assert log_ax.get_xscale() == "log" and lin_ax.get_xscale() == "linear"
    assert lin_ax.lines[0].get_ydata()[-1] == 2.0
