"""Figures draw what their captions say, readably (checked on the artists, not on pixels)."""

import itertools

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.patches import Rectangle

from qpvfs.report.figures import (
    DPI,
    FIGURES,
    MIN_FONT,
    acceleration_figure,
    caption,
    convergence_span,
    image_figure,
    save,
    styles,
    sweep_figure,
    time_span,
    velocity_figure,
)

BOUNDS, EPS = (-0.4, 0.4, -0.3, 0.3), (0.05, 0.05)


def run(N=50, n=6, jump_at=30):
    t = np.arange(N) * 0.01
    s = np.column_stack([np.linspace(0.1, 0.0, N), np.zeros(N), np.linspace(0.35, 0.2, N), np.zeros(N)])
    qdot = np.zeros((N, n))
    qdot[jump_at:, 0] = 1.0  # one jump of 1 at iteration jump_at
    h = np.ones((N, 4))
    h[:26, 2:] = np.linspace(0.0, 1.0, 26)[:, None]  # point 2 crosses the buffer, reaches 1 at 25
    return {"t": t, "s": s, "e": s - s[-1] + 1e-9, "qdot": qdot, "v": qdot[:, :6], "h": h,
            "secondary": np.zeros((N, n)), "g": np.zeros((N, n)), "q": np.zeros((N, n)),
            "q_lower": -np.ones(n), "q_upper": np.ones(n)}


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def runs():
    return {"a": run()}


def _every_figure(runs, arm=False):
    context = {"image": {"bounds": BOUNDS, "eps": EPS}, "velocity": {"arm": arm}, "acceleration": {"arm": arm}}
    return {name: draw(runs, **context.get(name, {})) for name, draw in FIGURES.items()}


def test_image_figure_draws_the_border_and_the_buffer(runs):
    ax = image_figure(runs, BOUNDS, EPS).axes[0]
    rectangles = [p for p in ax.patches if isinstance(p, Rectangle)]
    extents = sorted((r.get_x(), r.get_y(), r.get_width(), r.get_height()) for r in rectangles)
    np.testing.assert_allclose(extents, [(-0.4, -0.3, 0.8, 0.6), (-0.35, -0.25, 0.7, 0.5)])
    assert len(ax.lines) == 2 * 3  # per point: trajectory, start, desired


def test_acceleration_figure_shows_the_jump_at_its_time(runs):
    line = acceleration_figure(runs).axes[0].lines[0]
    assert line.get_ydata().max() == pytest.approx(1.0 / 0.01)
    assert line.get_xdata()[np.argmax(line.get_ydata())] == pytest.approx(0.30)  # s, not iterations


def test_the_time_axis_is_cropped_to_where_things_happen():
    events = {"a": run(N=400)}  # the last event (point 2 reaches 1) at iteration 25
    events["a"]["e"] = np.outer(np.exp(-5.0 * events["a"]["t"]), [0.1, 0.2, 0.0, 0.1])  # 1e-3 of e_0 at 1.38 s
    assert time_span(events) == pytest.approx(0.37)  # 1.5 x 25 iterations, in s
    norm = np.linalg.norm(events["a"]["e"], axis=1)
    settled = 0.01 * (np.flatnonzero(norm < 1e-3 * norm[0])[0] + 1)  # s, after the events
    assert convergence_span(events) == pytest.approx(settled) and settled > 0.37
    for name, fig in _every_figure(events).items():
        end = {"image": None, "error": settled, "jumps": None}.get(name, 0.37)
        if end is not None:
            assert all(ax.get_xlim() == pytest.approx((0.0, end)) for ax in fig.axes if ax.get_visible()), name
    quiet = {"a": {**events["a"], "h": np.ones((400, 4))}}  # no event: up to ||e|| < 1e-3 ||e_0||
    assert time_span(quiet) == pytest.approx(settled)


def test_twenty_runs_get_twenty_different_styles_and_fonts_stay_readable():
    pairs = styles(20)
    assert len({(c, ls) for c, ls in pairs}) == 20
    many = {f"run {i}": run(jump_at=10 + i) for i in range(20)}
    for name, fig in _every_figure(many).items():
        for ax in fig.axes:
            drawn = [(line.get_color() if isinstance(line.get_color(), str) else tuple(line.get_color()),
                      line.get_linestyle()) for line in ax.lines if line.get_label() in many]
            assert len(drawn) == len(set(drawn)), name
        fonts = [t.get_fontsize() for t in fig.findobj(lambda a: hasattr(a, "get_fontsize") and a.get_text())]
        assert fonts and min(fonts) >= MIN_FONT, name


def test_every_axis_has_a_unit_and_the_arm_shows_joint_velocities_in_rad_s():
    arm = {"a": run(n=7)}
    for name, fig in {**_every_figure({"a": run()}), **_every_figure(arm, arm=True)}.items():
        for ax in (ax for ax in fig.axes if ax.get_visible()):
            assert "(" in ax.get_xlabel() and ax.get_ylabel(), (name, ax.get_title())
            assert "(" in ax.get_ylabel() or ax.get_ylabel() in ("cm/s", "deg/s", "rad/s"), (name, ax.get_ylabel())
    plt.close("all")
    units = [ax.get_ylabel() for ax in velocity_figure(arm, arm=True).axes]
    assert units == ["cm/s", "deg/s", "rad/s"]
    assert [ax.get_ylabel() for ax in velocity_figure({"a": run()}).axes] == ["cm/s", "deg/s"]
    assert "rad/s²" in acceleration_figure(arm, arm=True).axes[0].get_ylabel()


def text_boxes(fig):
    """The drawn extents of a figure's legends and its visible axes' titles, labels and legends."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [fig_legend.get_window_extent(renderer) for fig_legend in fig.legends]
    for ax in (ax for ax in fig.axes if ax.get_visible()):
        boxes += [t.get_window_extent(renderer) for t in (ax.title, ax.xaxis.label, ax.yaxis.label) if t.get_text()]
        if ax.get_legend():
            boxes.append(ax.get_legend().get_window_extent(renderer))
    return boxes


def test_titles_labels_and_legends_do_not_overlap():
    many = {f"run {i}": run(jump_at=10 + i) for i in range(7)}
    for name, fig in _every_figure(many, arm=False).items():
        for one, other in itertools.combinations(text_boxes(fig), 2):
            assert not one.overlaps(other), name


def test_sweep_figure_has_log_scales_and_a_title_apart_from_the_panels():
    hs = np.array([1.0, 0.1, 0.01, 0.0])
    fig = sweep_figure({"law": (hs, np.array([[0.0], [1e-3], [1e-6], [2.0]]))}, "adding a feature")
    log_ax, lin_ax = fig.axes
    assert (log_ax.get_xscale(), log_ax.get_yscale()) == ("log", "log")
    assert (lin_ax.get_xscale(), lin_ax.get_yscale()) == ("linear", "log")
    assert lin_ax.lines[0].get_ydata()[-1] == 2.0 and lin_ax.lines[0].get_ydata()[0] == 1e-16  # 0 drawn at the floor
    fig.canvas.draw()
    title = fig._suptitle.get_window_extent()
    assert all(not title.overlaps(ax.title.get_window_extent()) and title.y0 >= ax.get_window_extent().y1
               for ax in fig.axes)


def test_figures_are_saved_at_150_dpi_and_each_has_a_caption(runs, tmp_path):
    from PIL import Image

    fig = acceleration_figure(runs)
    width_in = fig.get_size_inches()[0]
    save(fig, tmp_path / "a.png")
    with Image.open(tmp_path / "a.png") as image:
        assert DPI >= 150 and image.size[0] == pytest.approx(width_in * DPI, abs=2)
    for name in FIGURES:
        assert caption(name, arm=False) and caption(name, arm=True)
    assert "rad/s" in caption("velocity", arm=True) and "rad/s" not in caption("velocity", arm=False)
