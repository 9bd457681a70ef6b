"""Bad and odd inputs to qpvfs.hierarchy: named errors only, finite commands otherwise."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import activations, fuzz_settings, jacobians

from qpvfs.errors import QpvfsError
from qpvfs.hierarchy import METHODS, Level, get_stack

#: values a user may pass by mistake
JUNK = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                 st.text(max_size=3), st.just([1.0, "a"]), st.just(np.array([[np.nan]])), st.just(1e300),
                 st.just(np.ones((2, 2))), st.just(-1e-300), st.just(1 + 2j))


@pytest.mark.fuzz
@fuzz_settings
@given(J=st.one_of(JUNK, jacobians()), e=JUNK, h=JUNK, activation=JUNK, gain=JUNK)
def test_a_bad_level_is_a_named_error(J, e, h, activation, gain):
    try:
        level = Level(J, e, h, activation, gain)
    except QpvfsError as err:
        assert str(err)
        return
    assert 0.0 <= level.activation <= 1.0 and np.isfinite(level.J).all()


@pytest.mark.fuzz
@fuzz_settings
@given(method=st.one_of(st.sampled_from([*METHODS, "Classical", ""]), JUNK),
       formulation=st.one_of(st.sampled_from(["closed_form", "hqp", "wls", "lp"]), JUNK),
       backend=st.one_of(st.sampled_from([None, "numpy", "daqp", "qpsolvers:nope"]), JUNK),
       key=st.sampled_from(["eta", "max_buffer", "factor", "damping", "ridge", "rtol"]), value=JUNK)
def test_a_bad_stack_is_a_named_error(method, formulation, backend, key, value):
    try:
        stack = get_stack(method, formulation, backend, **{key: value})
    except QpvfsError as err:
        assert str(err)
        return
    assert stack.name.startswith(method)


@pytest.mark.fuzz
@fuzz_settings
@given(data=st.data(), depth=st.integers(1, 4), method=st.sampled_from(list(METHODS)))
def test_any_valid_stack_gives_a_finite_command(data, depth, method):
    n = data.draw(st.integers(2, 7))
    levels = []
    for _ in range(depth):
        J = data.draw(jacobians(max_rows=4, n=n))
        e = data.draw(st.lists(st.floats(-1e3, 1e3), min_size=J.shape[0], max_size=J.shape[0]).map(np.array))
        a = data.draw(st.sampled_from([0.0, 1e-9, 0.5, 1.0]))
        levels.append(Level(J, e, data.draw(activations(J.shape[0])), activation=a))
    g = np.linspace(-1.0, 1.0, n)
    params = {} if method == "weighted" else {"eta": data.draw(st.sampled_from([0.0, 1e-3]))}
    cmd = get_stack(method, **params).command(levels, g)
    assert np.isfinite(cmd.qdot).all() and np.isfinite(cmd.projector).all()
    np.testing.assert_allclose(cmd.qdot, cmd.main + cmd.secondary)
