"""docs/extending.md as a user would do it: a law, a constraint and a backend defined outside
the package, registered, and run on the closed form, wls and hqp."""

import numpy as np
import pytest

from qpvfs.backends import QP, Backend, Solution
from qpvfs.command import Context
from qpvfs.constraints import CONSTRAINTS, Constraint, register_constraint
from qpvfs.errors import DomainError
from qpvfs.laws import LAWS, Law, get_law, law_names, register_law
from qpvfs.task import Task, Term
from qpvfs.validation import check_positive


# --- the examples of docs/extending.md (not registered at import: see the fixture) ---

class MeanGain(Law):
    """The mean of two classical laws (seed 003 (2)) of gains ``gain`` and ``gain_b``:
    qdot = -(gain + gain_b) / 2 (HJ)^+ He + (I - (HJ)^+ HJ) g."""

    name, equation = "mean_gain", "mean of two 003 (2)"
    defaults = {"gain": 0.5, "gain_b": 1.5}

    def _check_params(self):
        super()._check_params()
        self.gain_b = check_positive("gain_b", self.params["gain_b"])

    def terms(self, J, e, h):
        HJ, He = h[:, None] * J, h * e
        return [Term(Task(HJ, -self.gain * He), main=0.5, secondary=0.5),
                Term(Task(HJ, -self.gain_b * He), main=0.5, secondary=0.5)]


class SpeedLimit(Constraint):
    """|qdot_i| <= vmax for every joint (rad/s)."""

    kind = "speed_limit"
    defaults = {"vmax": 1.0}

    def _check_params(self, params):
        return {"vmax": check_positive("vmax", params["vmax"])}

    def rows(self, J, e, h, context):
        n = J.shape[1]
        return np.eye(n), np.full(n, -self.vmax), np.full(n, self.vmax)


class KktBackend(Backend):
    """Equality-constrained QPs by their KKT system (no inequality)."""

    name = "kkt"

    def _solve(self, qp: QP) -> Solution:
        if qp.n_in:
            self.fail(qp, "inequalities unsupported")
        A = qp.A if qp.n_eq else np.zeros((0, qp.n))
        b = qp.b if qp.n_eq else np.zeros(0)
        K = np.block([[qp.P, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
        xy = np.linalg.lstsq(K, np.concatenate([-qp.q, b]), rcond=None)[0]
        return Solution(xy[: qp.n], xy[qp.n:], backend=self.name)


@pytest.fixture
def registered():
    """Register the law and the constraint as a user module would, and forget them after."""
    register_law(MeanGain)
    register_constraint(SpeedLimit)
    yield
    del LAWS["mean_gain"], CONSTRAINTS["speed_limit"]


@pytest.fixture
def task(rng):
    J, e, g = rng.standard_normal((6, 4)), rng.standard_normal(6), rng.standard_normal(4)
    return J, e, np.array([1.0, 1.0, 0.3, 0.0, 1.0, 1.0]), g


FORMULATIONS = [("closed_form", None), ("wls", "numpy"), ("hqp", "numpy"), ("hqp", "qpsolvers:quadprog")]


@pytest.mark.parametrize(("formulation", "backend"), FORMULATIONS)
def test_the_toy_law_is_the_classical_law_of_the_mean_gain(registered, task, formulation, backend):
    assert "mean_gain" in law_names()
    law = get_law("mean_gain", formulation, backend, gain=0.4, gain_b=1.2)
    ref = get_law("classical", formulation, backend, gain=0.8)
    cmd, expected = law.command(*task), ref.command(*task)
    np.testing.assert_allclose(cmd.qdot, expected.qdot, atol=1e-10)
    np.testing.assert_allclose(cmd.secondary, expected.secondary, atol=1e-10)
    np.testing.assert_allclose(cmd.projector, expected.projector, atol=1e-8)


def test_the_toy_law_checks_its_parameters_first(registered):
    with pytest.raises(DomainError, match=r"gain_b must be > 0; got -1"):
        get_law("mean_gain", "hqp", "numpy", gain_b=-1)
    with pytest.raises(DomainError, match=r"law 'mean_gain' has no parameter 'eta'"):
        get_law("mean_gain", eta=1.0)


@pytest.mark.parametrize("formulation", ["wls", "hqp"])
@pytest.mark.parametrize("name", ["mean_gain", "continuous", "norm_switched"])
def test_the_toy_constraint_holds_on_the_toy_and_the_paper_laws(registered, task, name, formulation):
    J, e, h, g = task
    law = get_law(name, formulation, "qpsolvers:quadprog", constraints=[{"kind": "speed_limit", "vmax": 0.1}])
    assert not law.needs_context
    qdot = law(J, 10.0 * e, h, 10.0 * g)
    assert np.abs(qdot).max() <= 0.1 * (1 + 1e-9)
    assert np.abs(qdot).max() >= 0.1 * (1 - 1e-9)  # binding: the unconstrained law is far faster
    wide = get_law(name, formulation, "qpsolvers:quadprog", constraints=[SpeedLimit(vmax=1e3)])
    free = get_law(name, formulation, "qpsolvers:quadprog")
    np.testing.assert_allclose(wide(J, e, h, g), free(J, e, h, g), atol=1e-8)


def test_the_toy_constraint_with_a_builtin_one(registered, task):
    J, e, h, g = task
    limits = {"kind": "joint_limits", "q_min": -np.ones(4), "q_max": np.ones(4), "qdot_max": np.full(4, 1.0), "dt_s": 0.1}
    law = get_law("mean_gain", "hqp", "qpsolvers:quadprog", constraints=[SpeedLimit(vmax=0.1), limits])
    qdot = law(J, 10.0 * e, h, g, context=Context(q=np.array([0.995, 0.0, 0.0, 0.0])))
    assert qdot[0] <= (1.0 - 0.995) / 0.1 + 1e-9 and np.abs(qdot).max() <= 0.1 + 1e-9


def test_no_closed_form_with_the_toy_constraint(registered):
    with pytest.raises(DomainError, match=r"closed_form formulation takes no constraint"):
        get_law("mean_gain", constraints=[SpeedLimit()])


@pytest.mark.parametrize("formulation", ["wls", "hqp"])
def test_a_backend_object_needs_no_registration(task, formulation):
    law = get_law("classical", formulation, KktBackend())
    np.testing.assert_allclose(law(*task), get_law("classical", formulation, "numpy")(*task), atol=1e-9)
    assert law.params["backend"] == "kkt"


class DoubledError(Law):
    """A law of one task, given as ``task``: the classical law on 2 e with half the gain."""

    name, equation = "doubled_error", "003 (2) on 2 e"

    def task(self, J, e, h):
        return Task(h[:, None] * J, -(0.5 * self.gain) * (h * (2.0 * e)))


@pytest.mark.parametrize(("formulation", "backend"), [*FORMULATIONS, ("wls", "proxsuite"), ("hqp", "proxsuite")])
def test_a_law_given_by_its_task_is_derived_on_every_formulation(task, formulation, backend):
    """A user law defining only ``task`` (no ``terms``): its terms are [Term(task)], and every
    formulation, the QP ones through their path without the list of terms, gives the
    classical law's command (the same task)."""
    register_law(DoubledError)
    try:
        law = get_law("doubled_error", formulation, backend)
        ref = get_law("classical", formulation, backend)
        [term] = law.law.terms(*task[:3]) if formulation != "closed_form" else law.terms(*task[:3])
        assert term.main == term.secondary == 1.0
        for g in (None, task[3]):
            cmd, expected = law.command(*task[:3], g), ref.command(*task[:3], g)
            np.testing.assert_allclose(cmd.qdot, expected.qdot, atol=1e-10)
            np.testing.assert_allclose(cmd.secondary, expected.secondary, atol=1e-10)
    finally:
        del LAWS["doubled_error"]
