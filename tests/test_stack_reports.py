"""A stack comparison's report: its events table and figures, drawn from synthetic stack
runs whose insertions, removals and jumps are known (tests/stack_runs.py); every other
report stays byte-identical."""

import dataclasses
import json

import matplotlib.pyplot as plt
import numpy as np
import pytest
from stack_runs import stack_run
from test_figures import text_boxes

from qpvfs.comparison import FIGURE_NAMES, load_comparison
from qpvfs.errors import DomainError, ShapeError
from qpvfs.report import environment, write_comparison_report
from qpvfs.report.comparison import STACK_FIGURES
from qpvfs.report.figures import FIGURES, caption, joints_figure, jumps_figure, levels_figure
from qpvfs.simulate import RunResult

PLAIN_KEYS = ("weights", "level_names")


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def plain(traj):
    """A run without a stack: the camera task's e, h only."""
    return {k: v for k, v in traj.items() if k not in PLAIN_KEYS}


def results(comparison, trajectories):
    return [RunResult(run.label, run.law, "max_iterations", len(traj["t"]), 0.0, trajectory=traj)
            for run, traj in zip(comparison.runs, trajectories)]


@pytest.fixture
def comparison():
    base = load_comparison("seed003_case1")
    return dataclasses.replace(base, runs=base.runs[:2], figures=("error", *STACK_FIGURES))


def test_a_stack_report_tables_each_insertion_and_removal_with_its_jump(comparison, tmp_path):
    write_comparison_report(comparison, results(comparison, [stack_run(), plain(stack_run())]), tmp_path,
                            environment())
    folder = tmp_path / comparison.name
    text = (folder / "report.md").read_text()
    first, second = (run.label for run in comparison.runs)
    table = text.split("## Insertions and removals\n\n")[1].split("\n\n")[0].splitlines()
    assert table[0] == "| run | level or row | change | t (s) | peak accel | peak / floor |"
    assert table[2:] == [  # jumps of 0.25, 1, 0.5, 2, 3 rad/s over dt = 0.01 s, floor 0.2 rad/s²
        f"| {first} | camera P2 | removal | 0.51 to 0.6 | 25 | 125 |",
        f"| {first} | limits (whole level) | insertion | 1 | 100 | 500 |",
        f"| {first} | limits joint 3 | insertion (partial) | 1.51 to 1.8 | 50 | 250 |",  # 0 -> 0.5 -> 0
        f"| {first} | limits (whole level) | removal | 2.01 to 2.2 | 200 | 1e+03 |",
        f"| {first} | posture (whole level) | insertion | 2.41 to 2.6 | 300 | 1.5e+03 |",
        f"| {second} | camera P2 | removal | 0.51 to 0.6 | 25 | 125 |",  # the plain run: its camera task
    ]
    for number, name in enumerate(comparison.figures, 1):
        assert (folder / f"{name}.png").is_file() and f"![{name}]({name}.png)\n\n*Figure {number}. " in text
    runs = json.loads((folder / "metrics.json").read_text())["runs"]
    assert [r["peak_over_floor"] for r in runs[first]["continuity"]["stack_events"]] == pytest.approx(
        [np.hypot(size, 2e-3) / 2e-3 for size in (0.25, 1.0, 0.5, 2.0, 3.0)])
    assert "stack_events" not in runs[second]["continuity"]


def test_a_report_without_a_stack_is_byte_identical_whatever_figures_it_lists(comparison, tmp_path):
    runs = results(comparison, [plain(stack_run()), plain(stack_run())])
    write_comparison_report(dataclasses.replace(comparison, figures=("error",)), runs, tmp_path / "one", environment())
    write_comparison_report(comparison, runs, tmp_path / "two", environment())
    one, two = tmp_path / "one" / comparison.name, tmp_path / "two" / comparison.name
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())
    assert all(p.read_bytes() == (two / p.name).read_bytes() for p in one.iterdir() if p.suffix in (".md", ".json", ".csv")
               and p.name not in ("timings.json", "timings.md"))
    assert "Insertions and removals" not in (one / "report.md").read_text()
    assert set(STACK_FIGURES) <= set(FIGURE_NAMES) <= set(FIGURES)


def test_the_levels_figure_draws_each_level_s_active_error_activation_and_events():
    runs = {"stack": stack_run(), "plain": plain(stack_run())}
    fig = levels_figure(runs, window=5)
    errors, activations = fig.axes[:4], fig.axes[4:]  # row by row: the errors, then the activations
    assert [ax.get_title() for ax in errors] == ["level 1: limits (joint_limits)", "level 2: camera (image_points)",
                                                 "level 3: centre (point_centering)", "level 4: posture (posture)"]
    assert all(ax.get_yscale() == "log" for ax in errors)
    traj = runs["stack"]
    limits = errors[0].lines[0]  # sqrt(sum h e^2): e = exp(-t), rows 1 and (after 1.5 s) 2 active
    t = traj["t"][:len(limits.get_xdata())]
    expected = np.exp(-t) * np.sqrt(1.0 + traj["h_limits"][:len(t), 2])
    np.testing.assert_allclose(limits.get_ydata(), expected)
    assert np.isnan(errors[2].lines[0].get_ydata()).all()  # centre has no active row: a gap, not a zero
    markers = [(line.get_marker(), line.get_markerfacecolor() == "none", line.get_xdata()[0])
               for line in errors[0].lines[1:]]
    assert markers == [("^", False, pytest.approx(1.0)), ("^", True, pytest.approx(1.51)),
                       ("v", False, pytest.approx(2.01))]
    assert len(errors[1].lines) == 2 + 2  # camera: the stack run and the plain run, each with its P2 removal
    np.testing.assert_allclose(activations[0].lines[0].get_ydata(), traj["activation_limits"][:len(t)])
    assert len(activations[1].lines) == 1  # the plain run has no activation to draw


def test_the_joints_figure_normalises_to_the_limits_and_leaves_out_unlimited_joints():
    traj = stack_run()
    traj["q_upper"] = np.array([1.0, np.inf, 1.5])  # joint 2 has no upper limit
    ax = joints_figure({"arm": traj}, buffer=np.array([0.2, 0.2, 0.5])).axes[0]
    curves = [line for line in ax.lines if len(line.get_xdata()) > 2]
    assert len(curves) == 2 and ax.get_title() == "arm (joints 2: no limits)"
    np.testing.assert_allclose(curves[0].get_ydata(), (traj["q"][:len(curves[0].get_ydata()), 0] + 1.0) / 2.0)
    levels = sorted(line.get_ydata()[0] for line in ax.lines if len(line.get_xdata()) == 2)
    assert levels == pytest.approx([0.0, 0.1, 0.25, 0.75, 0.9, 1.0])  # limits; 0.2 rad of 2, 0.5 of 2 inside
    assert "dashed" in caption("joints", arm=True, buffer=True) and "dashed" not in caption("joints", arm=True)
    with pytest.raises(DomainError, match=r"joints figure: needs runs of an arm \(logging q, q_lower, q_upper\)"):
        joints_figure({"camera": {k: v for k, v in traj.items() if k != "q"}})
    with pytest.raises(ShapeError, match=r"buffer must have length 3; got length 2"):
        joints_figure({"arm": traj}, buffer=[0.1, 0.2])
    with pytest.raises(DomainError, match=r"buffer must be finite widths >= 0 \(rad\); got \[-0.1, -0.1, -0.1\]"):
        joints_figure({"arm": traj}, buffer=-0.1)


def test_the_jumps_figure_has_one_bar_per_run_and_event_from_the_floor():
    slow = stack_run(jumps=((55, 1, 0.25), (100, 1, 0.01), (155, 2, 0.5), (210, 1, 2.0), (250, 2, 3.0)))
    ax = jumps_figure({"jumpy": stack_run(), "smooth": slow}, window=5).axes[0]
    labels = [tick.get_text() for tick in ax.get_yticklabels()]
    assert labels == ["camera P2 removed", "limits (whole level) inserted", "limits joint 3 inserted",
                      "limits (whole level) removed", "posture (whole level) inserted"]
    right = [patch.get_x() + patch.get_width() for patch in ax.patches]  # jumpy's five bars, then smooth's
    assert all(patch.get_x() == 1.0 for patch in ax.patches) and len(right) == 10
    rows = [round(patch.get_y() + patch.get_height() / 2) for patch in ax.patches]
    assert rows == [0, 1, 2, 3, 4] * 2  # each bar in its event's row
    np.testing.assert_allclose(right[1], np.hypot(1.0, 2e-3) / 2e-3)  # jumpy: the limits' step insertion
    np.testing.assert_allclose(right[6], np.hypot(0.01, 2e-3) / 2e-3)  # smooth: 100 times smaller a jump
    assert right[5:6] + right[7:] == pytest.approx(right[:1] + right[2:5])  # the other events alike
    assert ax.get_xscale() == "log" and ax.get_legend().get_texts()[1].get_text() == "smooth"


def test_the_stack_figures_keep_text_apart_and_readable_with_many_runs():
    import itertools

    from qpvfs.report.figures import MIN_FONT

    many = {f"run {i}": stack_run() for i in range(7)}
    for fig in (levels_figure(many), joints_figure(many, buffer=0.1), jumps_figure(many)):
        assert not any(one.overlaps(other) for one, other in itertools.combinations(text_boxes(fig), 2))
        fonts = [t.get_fontsize() for t in fig.findobj(lambda a: hasattr(a, "get_fontsize") and a.get_text())]
        assert fonts and min(fonts) >= MIN_FONT
    twenty = {f"run {i}": stack_run() for i in range(20)}
    drawn = [(tuple(line.get_color()), line.get_linestyle()) for line in levels_figure(twenty).axes[0].lines
             if line.get_label() in twenty]
    assert len(drawn) == len(set(drawn)) == 20


def test_a_row_s_repeated_insertions_share_a_line_and_a_level_s_do_not(comparison, tmp_path):
    traj = stack_run(jumps=((155, 2, 0.5), (252, 2, 3.0), (420, 1, 1.0), (455, 1, 4.0)))
    h = traj["h_limits"]
    h[400:430, 2], h[450:470, 2] = 0.5, 0.5  # joint 3 enters its buffer twice more, the level on
    traj["activation_limits"][:] = np.r_[np.zeros(100), np.ones(100), np.zeros(200), np.ones(200)]
    traj["weights"][:, :3] = traj["activation_limits"][:, None] * h
    (first, _) = (run.label for run in comparison.runs)
    write_comparison_report(comparison, results(comparison, [traj, plain(stack_run())]), tmp_path, environment())
    table = (tmp_path / comparison.name / "report.md").read_text().split("## Insertions and removals\n\n")[1]
    rows = [line for line in table.split("\n\n")[0].splitlines()[2:] if line.startswith(f"| {first} |")]
    assert [row.split(" | ")[1:4] for row in rows] == [
        ["camera P2", "removal", "0.51 to 0.6"],
        ["limits (whole level)", "insertion", "1"],  # steps at 100 and 400: two lines
        ["limits joint 3", "insertion (partial)", "1.51 to 1.8 and 2 more"],  # 151..180, 400..430, 450..470
        ["limits (whole level)", "removal", "2"],
        ["posture (whole level)", "insertion", "2.41 to 2.6"],
        ["limits (whole level)", "insertion", "4"]]
    assert rows[2].split(" | ")[4:6] == ["400", "2e+03 |"]  # the largest of the three: the jump of 4 at 455
