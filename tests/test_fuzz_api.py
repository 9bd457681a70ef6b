"""Bad input through the math and law API: only QpvfsError escapes, nothing non-finite returns.

Every public function of operators, activation and camera, and every law in every
formulation (closed_form, wls, hqp) on numpy, proxsuite and qpsolvers:quadprog, is called
with arguments drawn from good values and their corruptions: wrong shapes, wrong types
(None, strings, bools, dicts, ragged lists), complex numbers, NaN and inf, magnitudes
beyond MAX_MAGNITUDE or subnormal, empty arrays, h outside [0, 1]. Each call either raises
a :class:`~qpvfs.errors.QpvfsError` or returns finite arrays; a command returned by an
inequality law satisfies its hard constraints.
"""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings, generators

from qpvfs import activation, camera, operators
from qpvfs.errors import QpvfsError
from qpvfs.formulations import Context
from qpvfs.laws import LAWS, Command, get_law

#: corruptions of a good array; "same" is listed several times so that half the calls are valid
ARRAY_KINDS = ["same"] * 10 + [
    "list", "int", "float32", "complex", "complex_zero", "nan", "inf", "huge", "max", "subnormal",
    "tiny", "empty", "shape", "flat", "bool", "str", "none", "scalar", "ragged", "dict", "object",
]
BAD_SCALARS = [None, "x", "0.5", True, 1j, np.complex128(0.5), np.nan, np.inf, -np.inf, -1.0, 0.0,
               1e60, 1e-320, [0.5], np.array([0.5]), {}, np.float32(0.5), np.int64(2), np.array(0.5)]
pytestmark = pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
BACKENDS = ["numpy", "proxsuite", "qpsolvers:quadprog"]
#: hard-constraint tolerance, relative to 1 + |bound| + ||C_i|| ||qdot|| (the rounding scale
#: of the row, as the backends' verification): the solvers' primal tolerance, with margin
HARD_TOL = 1e-6


def corrupt(kind: str, a: np.ndarray, rng: np.random.Generator):
    """``a`` corrupted as ``kind`` says (``same``: unchanged)."""
    if kind == "same" or not a.size and kind in ("nan", "inf", "huge", "max", "subnormal", "tiny"):
        return a
    if kind in ("nan", "inf", "huge", "max"):
        b = a.copy()
        b.flat[rng.integers(a.size)] = {"nan": np.nan, "inf": -np.inf, "huge": 1e51, "max": 1e308}[kind]
        return b
    return {
        "list": lambda: a.tolist(),
        "int": lambda: np.round(a).astype(int),
        "float32": lambda: a.astype(np.float32),  # inf beyond 3.4e38
        "complex": lambda: a + 0.5j,
        "complex_zero": lambda: a.astype(complex),
        "subnormal": lambda: a * 1e-310,
        "tiny": lambda: a * 1e-200,
        "empty": lambda: np.zeros((0,) * max(a.ndim, 1)),
        "shape": lambda: rng.standard_normal(tuple(rng.integers(0, 4, size=rng.integers(0, 4)))),
        "flat": lambda: a.ravel(),
        "bool": lambda: a > 0,
        "str": lambda: a.astype(str),
        "none": lambda: None,
        "scalar": lambda: 0.5,
        "ragged": lambda: [[1.0, 2.0], [3.0]],
        "dict": lambda: {"a": a},
        "object": lambda: np.array([*a.ravel()[:-1].tolist(), None], dtype=object),
    }[kind]()


@st.composite
def arrays(draw, good: np.ndarray, rng: np.random.Generator, extra=()):
    """``good`` or one of its corruptions."""
    kind = draw(st.sampled_from(ARRAY_KINDS + list(extra)))
    if kind == "out_of_range":
        return good + draw(st.sampled_from([1.5, -1.5, 1e-9]))
    return corrupt(kind, good, rng)


def scalars(good):
    """``good`` (a strategy) half the time, else one of BAD_SCALARS."""
    return st.one_of(good, st.sampled_from(BAD_SCALARS))


def finite(out):
    """Every array or number in ``out`` (nested in tuples and lists) is finite; an object
    (a Camera, a law) has nothing to check."""
    if isinstance(out, (tuple, list)):
        return all(finite(x) for x in out)
    if isinstance(out, Command):
        return finite((out.qdot, out.secondary, out.projector))
    if not isinstance(out, (np.ndarray, float, int)):
        return True
    a = np.asarray(out)
    return a.dtype == bool or bool(np.isfinite(a).all())


def outcome(call):
    """``call()``, or None if it raised a QpvfsError (any other exception fails the test)."""
    try:
        out = call()
    except QpvfsError:
        return None
    assert finite(out), out
    return out


@st.composite
def task(draw, k_max: int = 4, n_max: int = 6):
    """(J, e, h, g) of a random task at extreme but accepted scales, one of them possibly
    corrupted, and the generator."""
    rng = draw(generators())
    k, n = draw(st.integers(0, k_max)), draw(st.integers(1, n_max))
    args = {"J": rng.standard_normal((k, n)) * draw(st.sampled_from([1.0, 1e-45, 1e45])),
            "e": rng.standard_normal(k) * draw(st.sampled_from([1.0, 1e-300, 1e40, 0.0])),
            "h": rng.choice([0.0, 0.3, 1.0], size=k),
            "g": draw(st.sampled_from([None, rng.standard_normal(n)]))}
    bad = draw(st.sampled_from([None, "J", "e", "h", "g"]))
    if bad is not None:
        args[bad] = draw(arrays(np.zeros(n) if args[bad] is None else args[bad], rng,
                                ["out_of_range"] if bad == "h" else ()))
    return (*args.values(), rng)


OPERATORS = {
    "pinv": lambda J, e, h, x: operators.pinv(J, x),
    "damped_pinv": lambda J, e, h, x: operators.damped_pinv(J, x),
    "continuous_inverse": lambda J, e, h, x: operators.continuous_inverse(J, h, rtol=x),
    "continuous_inverse_reference": lambda J, e, h, x: operators.continuous_inverse_reference(J, h, rtol=x),
    "coupling_matrices": lambda J, e, h, x: operators.coupling_matrices(J, x),
    "projector": lambda J, e, h, x: operators.projector(J, x),
    "norm_projector": lambda J, e, h, x: operators.norm_projector(J, e),
    "switched_projector": lambda J, e, h, x: operators.switched_projector(J, e, 0.1, x),
    "max_buffer": lambda J, e, h, x: operators.continuous_inverse(J, h, max_buffer=x),
}


@pytest.mark.fuzz
@fuzz_settings
@given(task(), st.sampled_from(list(OPERATORS)), scalars(st.sampled_from([None, 0.0, 1e-3, 0.3, 2])))
def test_operators(data, name, x):
    J, e, h, _, _ = data
    outcome(lambda: OPERATORS[name](J, e, h, x))


@pytest.mark.fuzz
@fuzz_settings
@given(generators(), st.data())
def test_activation(rng, data):
    s = data.draw(arrays(rng.uniform(-0.6, 0.6, 2 * data.draw(st.integers(0, 3))), rng))
    bounds = data.draw(arrays(np.array([-0.5, 0.5, -0.4, 0.4]), rng))
    eps, x = data.draw(scalars(st.sampled_from([0.05, 0.1, 0.4]))), data.draw(scalars(st.floats(-1.0, 1.0)))
    e0, e1 = data.draw(scalars(st.just(0.1))), data.draw(scalars(st.just(0.3)))
    norm_e = data.draw(scalars(st.floats(0.0, 1.0)))
    outcome(lambda: activation.transient(x, eps))
    outcome(lambda: activation.transient(s, eps))
    h = outcome(lambda: activation.border_activation(s, bounds, eps))
    assert h is None or ((0.0 <= h) & (h <= 1.0)).all()
    lam = outcome(lambda: activation.switching_weight(norm_e, e0, e1))
    assert lam is None or 0.0 <= lam <= 1.0
    outcome(lambda: activation.adaptive_gain(norm_e, e0, e1))


@pytest.mark.fuzz
@fuzz_settings
@given(generators(), st.data())
def test_camera(rng, data):
    p = data.draw(st.integers(0, 3))
    points = data.draw(arrays(rng.uniform([-0.3, -0.3, -0.5], [0.3, 0.3, 2.0], (p, 3)), rng))
    s = data.draw(arrays(rng.uniform(-0.5, 0.5, 2 * p), rng))
    depth = data.draw(arrays(rng.uniform(0.0, 2.0, p), rng))
    desired = data.draw(arrays(rng.standard_normal((2 * p, 6)), rng))
    behind = data.draw(arrays(rng.random(p) < 0.3, rng))
    mode = data.draw(st.sampled_from([*camera.INTERACTION_MODES, "median", None, ["mean"]]))
    intrinsics = {key: data.draw(scalars(st.just(value))) for key, value in
                  data.draw(st.sampled_from([{}, {"u0": 320.0}, {"px": 800.0}, {"buffer_px": 40.0}])).items()}
    outcome(lambda: camera.project(points))
    outcome(lambda: camera.point_interaction_matrix(s, depth))
    outcome(lambda: camera.interaction_matrix(s, depth, mode, desired))
    cam = outcome(lambda: camera.Camera(**intrinsics))
    if cam is not None:
        outcome(lambda: cam.to_pixels(s))
        h = outcome(lambda: cam.activation(s, behind))
        assert h is None or ((0.0 <= h) & (h <= 1.0)).all()
        pose = data.draw(st.sampled_from([pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0])), None, np.eye(4)]))
        features = outcome(lambda: camera.PointFeatures(cam, points, pose, mode))
        if features is not None:
            features.observe(pin.SE3(pin.exp3(rng.normal(scale=0.3, size=3)), rng.uniform(-0.5, 1.5, 3)))
            assert finite((features.s, features.h, features.interaction()))


_LAWS: dict = {}


def law(name, formulation, backend, params):
    """The law, built once per (name, formulation, backend) at default parameters."""
    if params:
        return get_law(name, formulation=formulation, backend=backend, **params)
    key = (name, formulation, backend)
    if key not in _LAWS:
        _LAWS[key] = get_law(name, formulation=formulation, backend=backend)
    return _LAWS[key]


PARAMS = {"gain": st.sampled_from([0.5, 2.0]), "eta": st.sampled_from([1e-3, 1.0]),
          "e0": st.just(0.1), "e1": st.just(0.3), "max_buffer": st.just(4),
          "eps": st.just(1e-4), "ridge": st.just(1e-12), "rtol": st.just(1e-10)}


@pytest.mark.fuzz
@fuzz_settings
@given(task(), st.sampled_from(list(LAWS)), st.sampled_from(["closed_form", "wls", "hqp"]),
       st.sampled_from(BACKENDS), st.data())
def test_laws(data, name, formulation, backend, draw):
    J, e, h, g, _ = data
    keys = draw.draw(st.sets(st.sampled_from(sorted(PARAMS)), max_size=2))
    params = {key: draw.draw(scalars(PARAMS[key])) for key in sorted(keys)}
    if name == "dls" and backend != "numpy":  # eta^2 must be within the iterative solvers' reach
        params.setdefault("eta", 1e-2)
    made = outcome(lambda: law(name, formulation, None if formulation == "closed_form" else backend, params))
    if made is not None:
        cmd = outcome(lambda: made.command(J, e, h, g))
        if cmd is not None:
            assert finite((cmd.qdot, cmd.secondary, cmd.projector))


def _hard_rows(name, made, J, e, h, context):
    """(C, l, u) of the inequality law's hard constraints at (J, e, h, context)."""
    made = made.constraints[0]  # the checked parameters
    J, e, h = np.asarray(J, float), np.asarray(e, float), np.ones(len(e)) if h is None else np.asarray(h, float)
    if name == "decrease":
        HJ, He = h[:, None] * J, h * e
        return (HJ.T @ He)[None, :], np.array([-np.inf]), np.array([-made.gain * He @ He])
    if name == "visibility":
        s = np.asarray(context.s, float)
        lo, hi = np.resize(made.bounds[[0, 2]], s.size), np.resize(made.bounds[[1, 3]], s.size)
        inside = np.repeat(((s > lo) & (s < hi)).reshape(-1, 2).all(axis=1), 2)
        return made.dt_s * J[inside], (lo - s)[inside], (hi - s)[inside]
    q = np.asarray(context.q, float)
    return (np.eye(J.shape[1]), np.maximum(-made.qdot_max, (made.q_min - q) / made.dt_s),
            np.minimum(made.qdot_max, (made.q_max - q) / made.dt_s))


@pytest.mark.fuzz
@fuzz_settings
@given(task(k_max=4, n_max=4), st.sampled_from(["decrease", "visibility", "joint_limits"]),
       st.sampled_from(["wls", "hqp"]), st.sampled_from(BACKENDS), st.data())
def test_inequality_laws(data, name, formulation, backend, draw):
    J, e, h, g, rng = data
    k, n = (np.shape(J) + (0, 0))[:2] if isinstance(J, np.ndarray) and J.ndim == 2 else (4, 4)
    params = {}
    if name == "joint_limits":
        params = {"q_min": -np.ones(n), "q_max": np.ones(n), "qdot_max": draw.draw(arrays(np.full(n, 0.5), rng))}
    if name == "visibility":
        params = {"bounds": draw.draw(arrays(np.array([-0.5, 0.5, -0.4, 0.4]), rng))}
    if draw.draw(st.booleans()):
        params["gain"] = draw.draw(scalars(st.just(0.5)))
    s = draw.draw(arrays(rng.uniform(-0.6, 0.6, k + k % 2)[:k], rng))
    q = draw.draw(arrays(rng.uniform(-1.2, 1.2, n), rng))
    context = draw.draw(st.sampled_from([Context(s=s, q=q), None, {"s": s, "q": q}]))
    made = outcome(lambda: get_law(name, formulation, backend, **params))
    if made is None:
        return
    cmd = outcome(lambda: made.command(J, e, h, g, context=context))
    if cmd is None:
        return
    assert finite((cmd.qdot, cmd.secondary, cmd.projector))
    C, lo, hi = _hard_rows(name, made, J, e, h, context)
    Cq = C @ cmd.qdot
    scale = 1 + np.linalg.norm(C, axis=1) * np.linalg.norm(cmd.qdot)
    assert np.all(Cq >= lo - HARD_TOL * (scale + np.abs(lo))) and np.all(Cq <= hi + HARD_TOL * (scale + np.abs(hi))), \
        (name, formulation, backend, Cq, lo, hi)
