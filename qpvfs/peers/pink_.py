"""pink (``pin-pink``), the weighted-least-squares practice of the field, as a formulation.

``get_law(law, "pink", "qpsolvers:<solver>", posture_cost=..., damping=...)`` drives the
law's image-point task through pink: an :class:`ImagePointTask` (a ``pink.tasks.Task``
whose ``compute_error`` and ``compute_jacobian`` return the e and J given to the law) with a
cost per row from the activation h, and, when ``posture_cost`` > 0, pink's own
``PostureTask`` for the secondary motion, solved in one ``pink.solve_ik`` call on the
qpsolvers solver of the backend (with its tolerances). pink squares its costs into the QP
weights (``Task.compute_qp_objective``: W = diag(cost), H = (W J)^T W J), so cost = h
weighs row i of ||J qdot + gain e||^2 by h_i^2: the rows of (HJ, He), seed 000 eq. (9).

Each law is one weighted least-squares problem (:data:`PINK_LAWS`):

    min ||diag(c) (J qdot + gain e)||^2 + w^2 ||qdot - g||^2 + d ||qdot||^2

c = h for (18) and (2), the binary H^ for (17); d is pink's Tikhonov ``damping`` (eta^2
for (19), else ``damping``, pink's default 1e-12); w is ``posture_cost``. It is qpvfs's
``wls`` problem of the same law with eps = w^2 + d and target w^2 g / (w^2 + d) (exactly
eps = w^2 = 1e-6, wls' default, up to d, at the default w = 1e-3): pink differs from
qpvfs in how it builds and solves that problem at each call, not in the problem.

pink works in displacements over ``dt``: the law calls ``solve_ik`` with dt = 1 s and the
posture target one second of g ahead, so that its displacement is the velocity (every
term of the objective scales as dt^2: the velocity does not depend on dt). pink's
``Configuration`` is a model of n unbounded prismatic joints at q = 0, built once: the
task reads J and e from the loop, so the robot's kinematics update is counted in neither
pink's cost nor qpvfs's; pink's joint limits are off (``limits=[]``), as for qpvfs's laws.

The command's ``secondary`` is the motion the posture task's aim at g adds: qdot minus the
command with the posture task aiming at no motion (one more ``solve_ik``, run only when
``secondary`` is read: after the closed loop has timed the call). It is the part of qdot
due to g as for qpvfs's laws, ``projector @ g`` to the solver's tolerance, with
``projector`` the matrix the problem applies to g, w^2 (A^T A + (w^2 + d) I)^-1, A =
diag(c) J. (qdot minus the command without any posture task would add the posture task's
regularisation of the image task, w^2 ||qdot||^2, to the part due to g.)
"""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np

from qpvfs.command import Command, guarded_command
from qpvfs.errors import BackendError, DomainError, QpvfsError, SolverError
from qpvfs.validation import check_nonnegative, check_task

__all__ = ["PINK_LAWS", "Pink", "PinkLaw", "pink_classes"]

#: the laws pink solves, each one weighted least-squares task: the cost rows from h
PINK_LAWS = {
    "no_approx": "h",
    "full_approx": "binary h",
    "dls": "h",
    "classical": "h",
}
#: pink's default Tikhonov damping of ``solve_ik``
PINK_DAMPING = 1e-12
_DT = 1.0  # s: solve_ik's displacement over 1 s is the velocity


@lru_cache(maxsize=None)
def pink_classes():
    """(pink, ImagePointTask, PostureTask), pink imported on first use; a missing pin-pink
    is a :class:`BackendError` saying how to install it."""
    try:
        import pink
        from pink.tasks import PostureTask, Task
    except ImportError as err:
        raise BackendError(f"formulation 'pink' needs the pin-pink package (pip install pin-pink "
                           f"or pip install 'qpvfs[peers]'); importing it failed: {err}") from None

    class ImagePointTask(Task):
        """The image-point task e = s - s* (normalised coordinates), J = L cVe eJe: given to
        each call (:meth:`set`); ``cost`` the per-row weights (pink squares them)."""

        def __init__(self):
            super().__init__(cost=None, gain=1.0, lm_damping=0.0)
            self.J = self.e = None

        def set(self, J: np.ndarray, e: np.ndarray, cost: np.ndarray, gain: float) -> None:
            self.J, self.e, self.cost, self.gain = J, e, cost, gain

        def compute_error(self, configuration) -> np.ndarray:
            return self.e

        def compute_jacobian(self, configuration) -> np.ndarray:
            return self.J

        def __repr__(self) -> str:
            return f"ImagePointTask(cost={self.cost}, gain={self.gain})"

    return pink, ImagePointTask, PostureTask


class Pink:
    """The ``pink`` formulation (registered in :data:`qpvfs.formulations.FORMULATIONS`):
    its parameters, and :meth:`law`, which :func:`qpvfs.formulations.make_law` calls."""

    name = "pink"
    peer = True
    defaults = {"posture_cost": 1e-3, "damping": None}

    @staticmethod
    def check_params(posture_cost: float = 1e-3, damping: float | None = None) -> dict:
        """``posture_cost`` w >= 0 (0: no posture task); ``damping`` d >= 0 or None (pink's
        1e-12; eta^2 for (19))."""
        return {"posture_cost": check_nonnegative("posture_cost", posture_cost),
                "damping": None if damping is None else check_nonnegative("damping", damping)}

    @staticmethod
    def law(law, backend, constraints, *, name: str | None = None, **params) -> PinkLaw:
        """The law object ``law`` solved through pink on ``backend`` (a ``qpsolvers:`` one)."""
        shown = law.name if name is None else name
        if law.name not in PINK_LAWS or name is not None:
            raise DomainError(f"formulation 'pink' solves the laws that are one weighted least-squares task, "
                              f"{', '.join(PINK_LAWS)}; law {shown!r} is not one of them")
        if constraints:
            raise DomainError(f"formulation 'pink' takes no constraints (pink's own limits are off); "
                              f"got {[c.kind for c in constraints]} for law {shown!r}")
        if not backend.name.startswith("qpsolvers:"):
            raise DomainError(f"formulation 'pink' solves with pink.solve_ik through qpsolvers: backend must be "
                              f"'qpsolvers:<solver>'; got {backend.name!r}")
        if law.damping_param is not None and params["damping"] is not None:
            raise DomainError(f"law {law.name!r} sets pink's damping = {law.damping_param}^2: pass "
                              f"{law.damping_param}, not damping")
        pink_classes()  # a missing pin-pink fails here, when the law is built
        return PinkLaw(law, backend, **params)


class PinkLaw:
    """A law of :data:`PINK_LAWS` solved by ``pink.solve_ik`` (see the module docstring)."""

    needs_context = False

    def __init__(self, law, backend, posture_cost: float, damping: float | None):
        self.law, self.backend = law, backend
        self.name, self.formulation = law.name, Pink
        self.equation = f"{law.equation} by pink"
        self.posture_cost = posture_cost
        self.damping = law.eta**2 if law.damping_param else (PINK_DAMPING if damping is None else damping)
        self.params = {**law.params, "posture_cost": posture_cost, "damping": self.damping,
                       "backend": backend.name}
        self._binary = PINK_LAWS[law.name] == "binary h"
        self._pink, task, posture = pink_classes()
        self._task = task()
        self._posture = posture(cost=posture_cost) if posture_cost > 0 else None
        self._configuration = None  # built at the first call, for its n

    def __repr__(self) -> str:
        return f"PinkLaw({self.name!r}, {self.params})"

    def command(self, J, e, h=None, g=None, *, context=None) -> Command:
        """The command for J (k, n), e (k,), h (k,), g (n,) (checked here)."""
        return self.command_unchecked(*check_task(J, e, h, g))

    def __call__(self, J, e, h=None, g=None, *, context=None) -> np.ndarray:
        return self.command(J, e, h, g).qdot

    def command_unchecked(self, J, e, h, g, context=None) -> Command:
        """One ``solve_ik`` call (a second, with the posture task aiming at no motion, when
        ``secondary`` is read)."""
        cost = (h != 0.0).astype(float) if self._binary else h
        gain = self.law._gain(h * e) if self.law.name == "classical" else self.law.gain
        qdot = self._solve(J, e, cost, gain, g)
        P = self._projector(J, cost)
        if g is None:
            return guarded_command(self.name, qdot, None, P)
        if self._posture is None:  # g is not asked for
            return guarded_command(self.name, qdot, np.zeros_like(qdot), P)
        return _PinkCommand(qdot, lambda: self._solve(J, e, cost, gain, None), P)  # _solve checked qdot

    def _configuration_of(self, n: int):
        """pink's Configuration of n unbounded prismatic joints at q = 0 (cached for n)."""
        if self._configuration is None or self._configuration.model.nv != n:
            import pinocchio as pin

            model = pin.Model()
            for i in range(n):
                model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), f"q{i}")
            self._configuration = self._pink.Configuration(model, model.createData(), np.zeros(n))
        return self._configuration

    def _solve(self, J, e, cost, gain: float, g) -> np.ndarray:
        """pink.solve_ik for the image task (J, e, cost, gain) and the posture task aiming at
        g (no motion for None), on the backend's solver and settings, limits off; a failure
        is a :class:`SolverError`, a non-finite velocity a :class:`QpvfsError`."""
        n = J.shape[1]
        self._task.set(J, e, cost, gain * _DT)
        tasks = [self._task]
        if self._posture is not None:
            self._posture.set_target(np.zeros(n) if g is None else _DT * g)
            tasks.append(self._posture)
        try:
            with warnings.catch_warnings():  # qpsolvers' conversion notes (dense P to a sparse solver)
                warnings.simplefilter("ignore")
                v = self._pink.solve_ik(self._configuration_of(n), tasks, _DT, self.backend.solver,
                                        damping=self.damping, limits=[], safety_break=False, **self.backend.settings)
        except Exception as err:  # pink's NoSolutionFound, qpsolvers' errors, a solver's ValueError
            raise SolverError(f"pink.solve_ik ({self.backend.solver}) failed for law {self.name!r}: {err}",
                              status=err) from None
        if not np.isfinite(v).all():
            raise QpvfsError(f"law {self.name!r} (pink) produced a non-finite command {v}")
        return v

    def _projector(self, J: np.ndarray, cost: np.ndarray):
        """w^2 (A^T A + (w^2 + d) I)^-1, A = diag(cost) J, on first access (0 without posture,
        or where w^2 underflows, as in pink's QP). On A = U S V^T it is V diag(1 / (1 + (s/w)^2
        + d/w^2)) V^T: finite for any w > 0, 1 in null(A) at d = 0 (an inverse of
        A^T A + w^2 I at w = 1e-160 was inf and NaN there)."""
        w, n = self.posture_cost, J.shape[1]
        if not w * w:
            return np.zeros((n, n))

        def P():
            _, s, Vt = np.linalg.svd(cost[:, None] * J)
            with np.errstate(over="ignore"):  # (s/w)^2 = inf: that direction gets 0
                ratio = (np.r_[s, np.zeros(n - s.size)] / w) ** 2 + self.damping / w / w
            return (Vt.T / (1.0 + ratio)) @ Vt

        return P


class _PinkCommand(Command):
    """A pink command whose ``secondary`` (qdot minus the command with the posture task
    aiming at no motion) is solved on first access."""

    __slots__ = ("_alone",)

    def __init__(self, qdot: np.ndarray, alone, projector):
        super().__init__(qdot, None, projector)
        self._alone = alone

    @property
    def secondary(self) -> np.ndarray:
        if self._secondary is None:
            self._secondary = self._qdot - self._alone()
        return self._secondary
