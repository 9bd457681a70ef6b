"""Bad-input property suite of the [sweep] table and the sample draws: any table is a
spec within its documented ranges or a ScenarioError naming a sweep key; any valid spec
draws finite perturbations within its half-widths."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings

from qpvfs.errors import DomainError, ScenarioError
from qpvfs.scenario import load_scenario
from qpvfs.sweep import SweepSpec, draw_sample, parse_sweep, sample_scenario

SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-3, 2000), st.integers(-2**70, 2**70),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=3), inner, max_size=3)),
                      max_leaves=8)
KEYS = ["samples", "seed", "iterations", "runs", "pixel_noise", "depth_error", "intrinsics_error", "delay"]
INITIAL_KEYS = ["translation", "rotation", "rotation_unit"]
GOOD = {"samples": 5, "seed": 1, "iterations": 20, "runs": ["a"], "pixel_noise": 0.5, "depth_error": 0.1,
        "intrinsics_error": 0.05, "delay": True}
GOOD_INITIAL = {"translation": [0.1, 0.0, 0.2], "rotation": [3.0, 0.0, 179.0], "rotation_unit": "deg"}


@st.composite
def tables(draw):
    """A valid table with some keys replaced by arbitrary values, removed, or added."""
    table = {k: v for k, v in GOOD.items() if draw(st.booleans())}
    initial = {k: v for k, v in GOOD_INITIAL.items() if draw(st.booleans())}
    for key in draw(st.lists(st.sampled_from(KEYS + ["bogus"]), max_size=3)):
        table[key] = draw(VALUES)
    for key in draw(st.lists(st.sampled_from(INITIAL_KEYS + ["bogus"]), max_size=2)):
        initial[key] = draw(VALUES)
    if draw(st.booleans()):
        table["initial"] = initial if draw(st.integers(0, 9)) else draw(VALUES)
    return table


def _in_range(spec: SweepSpec) -> bool:
    t, r = spec.initial[:3], spec.initial[3:]
    return (1 <= spec.samples <= 10**6 and spec.seed >= 0 and (spec.iterations is None or spec.iterations >= 1)
            and all(0 <= x <= 1e3 for x in t) and all(0 <= x <= math.pi for x in r)
            and 0 <= spec.pixel_noise <= 100 and 0 <= spec.depth_error < 1 and 0 <= spec.intrinsics_error < 1
            and isinstance(spec.delay, bool) and (any(spec.initial) or bool(spec.loop_perturbations)))


@pytest.mark.fuzz
@fuzz_settings
@given(table=tables())
def test_any_table_is_a_spec_in_range_or_an_error_naming_a_sweep_key(table):
    try:
        spec = parse_sweep(table, "f.toml")
    except ScenarioError as err:
        assert str(err).startswith(("f.toml: key 'sweep.", "f.toml: table 'sweep'")), str(err)
        return
    assert _in_range(spec)


SCENARIO = load_scenario("seed000_exp1")


@pytest.mark.fuzz
@fuzz_settings
@given(translation=st.lists(st.floats(0, 1e3), min_size=3, max_size=3),
       rotation=st.lists(st.floats(0, math.pi), min_size=3, max_size=3),
       errors=st.tuples(st.floats(0, 100), st.floats(0, 0.999), st.floats(0, 0.999)),
       seed=st.integers(0, 2**64), index=st.integers(0, 10**9))
def test_any_valid_spec_draws_finite_perturbations_within_its_half_widths(translation, rotation, errors, seed, index):
    noise, depth, intrinsics = errors
    spec = parse_sweep({"initial": {"translation": translation, "rotation": rotation, "rotation_unit": "rad"},
                        "pixel_noise": noise, "depth_error": depth, "intrinsics_error": intrinsics, "delay": True})
    sample = draw_sample(spec, seed, index, 2, 5)
    assert np.all(np.abs(sample.initial) <= np.array(spec.initial))
    assert np.all(np.abs(sample.depth_scale - 1) <= depth) and np.all(sample.depth_scale > 0)
    assert np.all(np.abs(sample.intrinsics_scale - 1) <= intrinsics) and np.all(sample.intrinsics_scale > 0)
    assert sample.pixel_noise is None if noise == 0 else np.all(np.isfinite(sample.pixel_noise))
    try:
        moved = sample_scenario(SCENARIO, sample)
    except DomainError as err:
        assert str(err).startswith(f"sample {index}'s initial pose"), str(err)
    else:
        assert np.all(np.isfinite(moved.initial.homogeneous))
