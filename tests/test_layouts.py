"""Every array a user passes: each public entry point (the operators, every law on every
formulation, the stacks, pink, the activation and the robots) given its arrays strided,
Fortran-ordered, read-only, byte-swapped, float32 or integer gives the answer of a
C-contiguous float64 copy, and compiles no kernel again (qpvfs.validation.is_canonical:
inputs are normalised once, at the boundary). bool and complex arrays are named errors."""

import numpy as np
import pytest

import qpvfs
from qpvfs.compiled import compiled
from qpvfs.errors import DomainError
from qpvfs.hierarchy import METHODS, Level, get_stack
from qpvfs.laws import LAWS, get_law
from qpvfs.robots import FreeCamera, pose_to_se3
from qpvfs.validation import is_canonical


def _strided(a):
    out = np.zeros((a.shape[0] * 2,) + a.shape[1:], dtype=a.dtype)
    out[::2] = a
    return out[::2]


def _unaligned(a):
    out = np.frombuffer(bytearray(a.nbytes + 1), dtype=float, count=a.size, offset=1).reshape(a.shape)
    out[...] = a
    return out


def _read_only(a):
    a = a.copy()
    a.setflags(write=False)
    return a


#: layout -> how a C-contiguous float64 array is given in it (exact values: the same answer)
LAYOUTS = {
    "strided": _strided,
    "fortran": np.asfortranarray,
    "reversed twice": lambda a: a[::-1][::-1],
    "unaligned": _unaligned,
    "read-only": _read_only,
    "big-endian": lambda a: a.astype(">f8"),
    "float32": lambda a: a.astype(np.float32),
    "integer": lambda a: np.rint(a).astype(np.int64),
}


def _exact(layout, a):
    """What the entry point must treat the layout's array as: its float64 value."""
    return np.ascontiguousarray(LAYOUTS[layout](a), dtype=float)


def _kernel_signatures() -> int:
    """How many compiled specialisations every numba kernel of qpvfs holds."""
    import sys

    from numba.core.registry import CPUDispatcher

    return sum(len(obj.signatures) for name, module in list(sys.modules.items()) if name.startswith("qpvfs.")
               for obj in vars(module).values() if isinstance(obj, CPUDispatcher))


def _task(rng, k=8, n=6):
    # entries exact in float32
    J = rng.integers(-3, 4, (k, n)).astype(float)
    return J, rng.integers(-2, 3, k).astype(float), np.array([1.0, 1.0, 0.5, 1.0, 0.0, 1.0, 0.25, 1.0])[:k]


def _laws():
    """(label, build) of every law on every formulation it has (one QP backend), and pink."""
    for name in LAWS:
        for formulation in ("closed_form", "wls", "hqp"):
            backend = None if formulation == "closed_form" else "proxsuite"
            try:
                get_law(name, formulation, backend)
            except qpvfs.QpvfsError:  # a law without this formulation
                continue
            yield f"{name} {formulation}", lambda name=name, f=formulation, b=backend: get_law(name, f, b)
    yield "no_approx pink", lambda: get_law("no_approx", "pink", "qpsolvers:daqp")


def _stacks():
    """(label, build) of every stack method on each of its formulations."""
    for method, cls in METHODS.items():
        for formulation in cls.formulations:
            backend = "proxsuite" if formulation == "hqp" else None
            yield f"stack {method} {formulation}", lambda m=method, f=formulation, b=backend: get_stack(m, f, b)


def _two_levels(stack):
    return lambda J, e, h, g: stack([Level(J[:3], e[:3], h[:3]), Level(J[3:], e[3:], h[3:], activation=0.5)], g)


#: (label, build() -> call(J, e, h, g)): every public entry point taking a task, built anew
#: for each call (a QP law warm-starts from its previous solve)
CALLS = [("pinv", lambda: lambda J, e, h, g: qpvfs.pinv(J)),
         ("damped_pinv", lambda: lambda J, e, h, g: qpvfs.damped_pinv(J, 0.1)),
         ("continuous_inverse", lambda: lambda J, e, h, g: qpvfs.continuous_inverse(J, h)),
         ("continuous_inverse_reference", lambda: lambda J, e, h, g: qpvfs.continuous_inverse_reference(J, h)),
         ("projector", lambda: lambda J, e, h, g: qpvfs.projector(J)),
         ("norm_projector", lambda: lambda J, e, h, g: qpvfs.norm_projector(J, e)),
         ("switched_projector", lambda: lambda J, e, h, g: qpvfs.switched_projector(J, e, 0.1, 1.0)),
         ("coupling_matrices", lambda: lambda J, e, h, g: np.stack(qpvfs.coupling_matrices(J))),
         *((label, lambda build=build: build()) for label, build in _laws()),
         *((label, lambda build=build: _two_levels(build())) for label, build in _stacks())]


def test_every_entry_point_takes_every_layout_as_its_float64_copy_and_compiles_nothing():
    rng = np.random.default_rng(5)
    J, e, h = _task(rng)
    g = rng.integers(-2, 3, 6).astype(float)
    for label, build in CALLS:  # every kernel compiled for the canonical arrays
        build()(J, e, h, g)
    before = _kernel_signatures()
    for layout in LAYOUTS:
        exact = [_exact(layout, a) for a in (J, e, h, g)]
        for label, build in CALLS:
            given = [LAYOUTS[layout](a) for a in (J, e, h, g)]
            np.testing.assert_array_equal(build()(*given), build()(*exact), err_msg=f"{label}, {layout}")
    assert _kernel_signatures() == before or not compiled()


def test_the_activation_and_the_robots_take_every_layout():
    s, bounds = np.array([0.125, -0.25, 0.375, 0.0625]), np.array([-0.5, 0.5, -0.375, 0.375])
    pose = np.array([0.0, 0.0, 1.0, 0.125, 0.0, 0.0])
    for layout, give in LAYOUTS.items():
        if layout == "integer":
            continue  # no image bounds nor pose of integers
        np.testing.assert_array_equal(qpvfs.border_activation(give(s), give(bounds), 0.0625),
                                      qpvfs.border_activation(s, bounds, 0.0625), err_msg=layout)
        np.testing.assert_array_equal(FreeCamera(pose_to_se3(give(pose))).cMo.homogeneous,
                                      FreeCamera(pose_to_se3(pose)).cMo.homogeneous, err_msg=layout)


def test_checked_arrays_are_canonical():
    from qpvfs.validation import as_matrix, as_vector

    J = np.asfortranarray(np.eye(3))
    for a in (as_matrix("J", J), as_vector("e", _read_only(np.ones(3))), as_vector("e", np.ones(3, ">f8")),
              as_vector("e", np.arange(3)), as_vector("e", np.ones(6)[::2])):
        assert is_canonical(a)
    canonical = np.ones(3)
    assert as_vector("e", canonical) is canonical  # taken as it is


@pytest.mark.parametrize("bad", [np.ones((8, 6), dtype=bool), np.ones((8, 6), dtype=complex)])
def test_bool_and_complex_arrays_are_named_errors(bad):
    e = np.ones(8)
    with pytest.raises(DomainError, match=r"^J must be a real number or an array of real numbers"):
        get_law("continuous")(bad, e)
    with pytest.raises(DomainError, match=r"^J must be a real number or an array of real numbers"):
        Level(bad, e)


def test_a_closed_loop_takes_its_scenario_arrays_in_every_layout():
    import dataclasses

    from qpvfs.scenario import load_scenario
    from qpvfs.simulate import simulate

    scenario = load_scenario("seed000_exp1")
    points = scenario.points * 8.0  # exact in float32 and as integers
    for layout, give in LAYOUTS.items():
        runs = [simulate(dataclasses.replace(scenario, points=p), scenario.runs[0], 20).trajectory
                for p in (give(points), _exact(layout, points))]
        np.testing.assert_array_equal(runs[0]["qdot"], runs[1]["qdot"], err_msg=layout)
