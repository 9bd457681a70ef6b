"""The [sweep] table, the per-sample draws, the statistics and the `qpvfs sweep` parser."""

import argparse

import numpy as np
import pytest
from scipy.stats import binomtest

from qpvfs.errors import DomainError, ScenarioError, UnknownNameError
from qpvfs.robots import se3_to_pose
from qpvfs.scenario import load_scenario
from qpvfs.sweep import draw_sample, parse_sweep, sample_scenario
from qpvfs.sweep.command import add_sweep_parser, load_sweep
from qpvfs.sweep.statistics import bootstrap_interval, holm, paired, sign_test, wilson_interval

INITIAL = {"translation": [0.02, 0.03, 0.05], "rotation": [2.0, 4.0, 10.0], "rotation_unit": "deg"}


# -- the [sweep] table ---------------------------------------------------------------

def test_a_table_is_parsed_with_its_units_and_defaults():
    spec = parse_sweep({"samples": 12, "seed": 7, "iterations": 50, "tolerance": 1e-3, "runs": ["a", "b"],
                        "initial": INITIAL})
    assert (spec.samples, spec.seed, spec.iterations, spec.tolerance, spec.runs) == (12, 7, 50, 1e-3, ("a", "b"))
    np.testing.assert_allclose(spec.initial, [0.02, 0.03, 0.05, *np.deg2rad([2.0, 4.0, 10.0])])
    assert spec.loop_perturbations == () and not spec.delay
    loop = parse_sweep({"pixel_noise": 0.5, "delay": True})
    assert loop.loop_perturbations == ("pixel_noise", "delay") and loop.initial == (0.0,) * 6
    assert parse_sweep({"initial": {"rotation": [0.1, 0, 0], "rotation_unit": "rad"}}).initial[3] == 0.1


@pytest.mark.parametrize(("table", "match"), [
    ({"initial": INITIAL, "sample": 3}, r"key 'sweep.sample': expected one of the keys .*; found 'sample'"),
    ({"initial": INITIAL, "samples": 0}, r"'sweep.samples': expected an integer in \[1, 1000000\]; found 0"),
    ({"initial": INITIAL, "samples": 2.0}, r"'sweep.samples': expected an integer .*; found 2.0"),
    ({"initial": INITIAL, "seed": -1}, r"'sweep.seed': expected an integer >= 0; found -1"),
    ({"initial": INITIAL, "seed": True}, r"'sweep.seed': expected an integer >= 0; found True"),
    ({"initial": INITIAL, "iterations": 0}, r"'sweep.iterations': expected an integer >= 1; found 0"),
    ({"initial": INITIAL, "tolerance": 0}, r"'sweep.tolerance': expected a number > 0; found 0"),
    ({"initial": INITIAL, "tolerance": float("inf")}, r"'sweep.tolerance': expected a number > 0; found inf"),
    ({"initial": INITIAL, "runs": []}, r"'sweep.runs': expected a non-empty list of distinct run labels; found \[\]"),
    ({"initial": INITIAL, "runs": ["a", "a"]}, r"'sweep.runs': expected .*distinct.*; found \['a', 'a'\]"),
    ({"initial": {"translation": [0.1, 0.1]}}, r"'sweep.initial.translation': expected a list of 3 numbers"),
    ({"initial": {"translation": [0.1, -0.1, 0]}}, r"'sweep.initial.translation': expected 3 half-widths in \[0, 1000\] m"),
    ({"initial": {"rotation": [1, 1, 1]}}, r"'sweep.initial.rotation_unit': expected one of \['deg', 'rad'\]; found 'nothing \(missing key\)'"),
    ({"initial": {"rotation": [181, 0, 0], "rotation_unit": "deg"}}, r"'sweep.initial.rotation': expected 3 half-widths in \[0, 180\] deg"),
    ({"initial": {"translation": [0.1, 0, 0], "rotation_unit": "deg"}}, r"'sweep.initial.rotation_unit': expected no rotation_unit without rotation"),
    ({"initial": {"shift": [0.1, 0, 0]}}, r"'sweep.initial.shift': expected one of the keys"),
    ({"initial": [0.1]}, r"'sweep.initial': expected a table; found \[0.1\]"),
    ({"pixel_noise": -0.5}, r"'sweep.pixel_noise': expected a number >= 0.0 and <= 100; found -0.5"),
    ({"pixel_noise": float("nan")}, r"'sweep.pixel_noise': expected a number"),
    ({"depth_error": 1.0}, r"'sweep.depth_error': expected a relative error in \[0, 1\); found 1.0"),
    ({"intrinsics_error": "5%"}, r"'sweep.intrinsics_error': expected a relative error in \[0, 1\); found '5%'"),
    ({"delay": 1}, r"'sweep.delay': expected a boolean; found 1"),
    ({"samples": 10}, r"table 'sweep': expected at least one perturbation .*; found none"),
    ({"initial": {"translation": [0, 0, 0]}, "delay": False}, r"expected at least one perturbation"),
])
def test_every_bad_value_names_its_key(table, match):
    with pytest.raises(ScenarioError, match=match):
        parse_sweep(table, "c.toml")


def test_the_table_must_be_a_table():
    with pytest.raises(ScenarioError, match=r"c.toml: key 'sweep': expected a table; found 3"):
        parse_sweep(3, "c.toml")


# -- draws -----------------------------------------------------------------------------

SPEC = parse_sweep({"initial": INITIAL, "pixel_noise": 0.7, "depth_error": 0.1, "intrinsics_error": 0.05})


def _fields(sample):
    return [sample.initial, sample.depth_scale, sample.intrinsics_scale, sample.pixel_noise]


def test_a_sample_depends_on_the_seed_and_its_index_alone():
    forward = [draw_sample(SPEC, 11, i, 4, 30) for i in range(6)]
    backward = [draw_sample(SPEC, 11, i, 4, 30) for i in reversed(range(6))][::-1]
    for a, b in zip(forward, backward):
        for x, y in zip(_fields(a), _fields(b)):
            np.testing.assert_array_equal(x, y)
    assert not np.array_equal(forward[0].initial, forward[1].initial)
    assert not np.array_equal(forward[0].initial, draw_sample(SPEC, 12, 0, 4, 30).initial)


def test_the_draws_stay_in_their_ranges_and_switching_one_on_leaves_the_others():
    samples = [draw_sample(SPEC, 5, i, 4, 30) for i in range(200)]
    offsets = np.array([s.initial for s in samples])
    half = np.array(SPEC.initial)
    assert np.all(np.abs(offsets) <= half) and np.all(offsets.max(axis=0) > 0.9 * half)
    scales = np.array([s.depth_scale for s in samples])
    assert np.all(np.abs(scales - 1) <= 0.1) and scales.shape == (200, 4)
    assert np.all(np.abs(np.array([s.intrinsics_scale for s in samples]) - 1) <= 0.05)
    noise = np.concatenate([s.pixel_noise.ravel() for s in samples])
    assert abs(noise.std() / 0.7 - 1) < 0.02 and abs(noise.mean()) < 0.01  # 48000 draws: 3.2e-3 std error
    alone = parse_sweep({"initial": INITIAL})
    for s in samples[:5]:
        other = draw_sample(alone, 5, s.index, 4, 30)
        np.testing.assert_array_equal(other.initial, s.initial)
        assert other.pixel_noise is None and np.all(other.depth_scale == 1.0)


def test_a_shorter_horizon_sees_the_first_rows_of_the_noise():
    long, short = draw_sample(SPEC, 1, 3, 4, 50), draw_sample(SPEC, 1, 3, 4, 20)
    assert long.pixel_noise.shape == (50, 8)
    np.testing.assert_array_equal(short.pixel_noise, long.pixel_noise[:20])


def test_draws_refuse_bad_arguments():
    with pytest.raises(DomainError, match=r"seed must be an integer >= 0; got -1"):
        draw_sample(SPEC, -1, 0, 4, 30)
    with pytest.raises(DomainError, match=r"index must be an integer >= 0; got 1.0"):
        draw_sample(SPEC, 0, 1.0, 4, 30)
    with pytest.raises(DomainError, match=r"points must be an integer >= 1; got 0"):
        draw_sample(SPEC, 0, 1, 0, 30)


def test_the_sample_scenario_has_the_offset_initial_pose():
    scenario = load_scenario("seed000_exp1")
    sample = draw_sample(SPEC, 2, 0, 2, 10)
    moved = sample_scenario(scenario, sample)
    np.testing.assert_allclose(se3_to_pose(moved.initial), se3_to_pose(scenario.initial) + sample.initial,
                               atol=1e-14)
    assert moved.desired == scenario.desired and moved.runs == scenario.runs
    still = draw_sample(parse_sweep({"delay": True}), 2, 0, 2, 10)
    assert sample_scenario(scenario, still) is scenario


# -- statistics ------------------------------------------------------------------------

@pytest.mark.parametrize(("k", "n", "low", "high"), [  # Newcombe, Stat. Med. 17 (1998), Table I, method 3
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718),
    (29, 29, 0.8830, 1.0),
])
def test_wilson_interval_matches_the_textbook(k, n, low, high):
    assert wilson_interval(k, n) == pytest.approx((low, high), abs=5e-5)


@pytest.mark.parametrize("n", [1, 7, 100, 263, 10**6])
def test_wilson_interval_is_exactly_closed_at_0_and_1(n):
    """At k = 0 the low bound is 0, at k = n the high bound 1: not 3.5e-18 or 1 - 1e-16."""
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
    assert wilson_interval(0, n)[1] == pytest.approx(1 - wilson_interval(n, n)[0], abs=1e-15)


def test_wilson_interval_widens_with_the_confidence_and_refuses_bad_counts():
    l95, h95 = wilson_interval(7, 10)
    l99, h99 = wilson_interval(7, 10, 0.99)
    assert l99 < l95 < 0.7 < h95 < h99
    with pytest.raises(DomainError, match=r"n must be an integer >= 1; got 0"):
        wilson_interval(0, 0)
    with pytest.raises(DomainError, match=r"successes must be at most n = 3; got 4"):
        wilson_interval(4, 3)
    with pytest.raises(DomainError, match=r"confidence must be a number in \(0, 1\); got 95"):
        wilson_interval(1, 3, 95)


@pytest.mark.parametrize(("wins", "losses"), [(0, 0), (0, 1), (3, 0), (9, 1), (1, 9), (5, 5), (37, 63), (60, 40), (0, 20)])
def test_sign_test_matches_scipy_binomtest(wins, losses):
    expected = 1.0 if wins + losses == 0 else binomtest(wins, wins + losses, 0.5).pvalue
    assert sign_test(wins, losses) == pytest.approx(expected, rel=1e-12)


def test_holm_matches_a_hand_computed_example():
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06 (monotone)
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02], rtol=1e-15)
    np.testing.assert_array_equal(holm([0.5, 0.9]), [1.0, 1.0])
    assert holm([]).size == 0
    with pytest.raises(DomainError, match=r"p_values must lie in \[0, 1\]; got \[0.5, 1.5\]"):
        holm([0.5, 1.5])


def test_bootstrap_is_reproducible_under_its_seed():
    x = np.random.default_rng(3).lognormal(size=60)
    a = bootstrap_interval(x, np.median, 42)
    assert a == bootstrap_interval(x, np.median, np.random.SeedSequence(42)) == bootstrap_interval(x, np.median, 42)
    assert a != bootstrap_interval(x, np.median, 43)
    assert a[0] < np.median(x) < a[1]
    assert bootstrap_interval(np.full(9, 2.5), np.median, 0) == (2.5, 2.5)
    with pytest.raises(DomainError, match=r"values must hold at least one value; got none"):
        bootstrap_interval([], np.median, 0)


def test_bootstrap_interval_of_the_95th_percentile_covers_it():
    x = np.arange(100.0)
    low, high = bootstrap_interval(x, lambda v, axis: np.percentile(v, 95, axis=axis), 1)
    assert 85.0 < low < np.percentile(x, 95) < high <= 99.0


def test_paired_counts_wins_losses_and_ties():
    assert paired([1, 2, 3, 4], [2, 2, 1, 5]) == (2, 1, 1)
    # within atol + rtol max(|a|, |b|): a tie (1.0005 vs 1: 5e-4 <= 1e-3 * 1.0005)
    assert paired([1.0, 1.0005, 1.0, 3.0], [1.0005, 1.0, 1.002, 1.0], rtol=1e-3) == (1, 1, 2)
    assert paired([0.0, 1e-10], [1e-10, 0.0], atol=1e-9) == (0, 0, 2)
    with pytest.raises(DomainError, match="rtol must be >= 0; got -1"):
        paired([1.0], [2.0], rtol=-1)


# -- qpvfs sweep -----------------------------------------------------------------------

def _parse(*argv):
    parser = argparse.ArgumentParser(prog="qpvfs", exit_on_error=False)
    add_sweep_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(["sweep", *argv])


def test_the_parser_reads_every_option():
    args = _parse("seed000_exp1", "--samples", "20", "--seed", "0", "--jobs", "2", "--out", "o")
    assert (args.comparison, args.samples, args.seed, args.jobs, args.scheduler) == ("seed000_exp1", 20, 0, 2, None)
    assert str(args.out) == "o" and args.func.__name__ == "sweep_command"
    args = _parse("c.toml", "--scheduler", "tcp://127.0.0.1:8786")
    assert (args.samples, args.seed, args.jobs, args.scheduler, str(args.out)) == (None, None, None, "tcp://127.0.0.1:8786", "sweeps")


@pytest.mark.parametrize("argv", [("c", "--samples", "0"), ("c", "--seed", "-1"), ("c", "--jobs", "1.5"),
                                  ("c", "--jobs", "2", "--scheduler", "tcp://h:1")])
def test_the_parser_refuses_bad_options(argv):
    with pytest.raises((SystemExit, argparse.ArgumentError)):
        _parse(*argv)


def test_a_comparison_without_a_sweep_table_is_refused():
    with pytest.raises(ScenarioError, match=r"seed003_case1.toml: key 'sweep': expected a \[sweep\] table"):
        load_sweep("seed003_case1")


def test_a_stack_comparison_is_refused(tmp_path):
    path = tmp_path / "stack.toml"
    path.write_text('scenario = "stack_centering_arm7"\n[sweep]\nsamples = 4\ndelay = true\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"stack.toml: key 'sweep': expected the comparison of a single-task "
                                            r"scenario .* 'stack_centering_arm7' is a stack of tasks"):
        load_sweep(path)


def test_the_command_sweeps_a_comparison_file_by_its_sweep_table(tmp_path):
    import io

    from rich.console import Console

    path = tmp_path / "short.toml"
    path.write_text('scenario = "seed000_exp1"\n[sweep]\nsamples = 3\niterations = 20\nruns = ["continuous"]\n'
                    '[sweep.initial]\ntranslation = [0.01, 0.01, 0.01]\n')
    args = _parse(str(path), "--jobs", "1", "--out", str(tmp_path / "out"))
    console = Console(file=io.StringIO(), width=200)
    result = args.func(args, console)
    lines = (tmp_path / "out" / "short" / "samples.csv").read_text().splitlines()
    assert [line.split(",")[:2] for line in lines[1:]] == [["0", "continuous"], ["1", "continuous"], ["2", "continuous"]]
    assert result.summary[0]["samples"] == 3
    assert "0 % [0, 56]" in console.file.getvalue()  # Wilson interval of 0/3: [0, 0.5615]


def test_a_sweep_only_comparison_is_found_by_name_and_an_unknown_one_lists_the_sweeps():
    from qpvfs.sweep.command import bundled_sweeps, find_sweep

    assert find_sweep("seed000_exp2_delay").parent.name == "sweeps"
    assert find_sweep("seed000_exp1").parent.name == "comparisons"
    comparison, spec = load_sweep("seed000_exp2_delay")
    assert comparison.scenario.name == "seed000_exp2" and spec.delay
    assert {"seed000_exp1", "seed000_exp2", "seed000_exp2_delay", "seed000_exp3", "seed003_case2",
            "seed000_exp1_short"} <= set(bundled_sweeps())
    assert "seed003_case1" not in bundled_sweeps()  # no [sweep] table
    with pytest.raises(UnknownNameError, match=r"no comparison file 'nope'; bundled sweeps: seed000_exp1, "):
        find_sweep("nope")
