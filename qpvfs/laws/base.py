"""The law base class: a law is defined once, by the tasks it asks of the robot.

A law is called as ``law(J, e, h=None, g=None) -> qdot``: ``J`` (k, n) task Jacobian, ``e``
(k,) task error, ``h`` (k,) activation of each row in [0, 1] (default all ones), ``g`` (n,)
secondary-task motion (default none). Its definition is :meth:`Law.terms`: the weighted
least-squares tasks (:class:`qpvfs.task.Term`) whose solutions make up the command; every
formulation (closed form, ``wls``, ``hqp``) derives the command from them
(:mod:`qpvfs.formulations`). A law may add a hand-written closed form
(:meth:`Law.closed_form`, the closed loop's fast path), tested equal to the derived one,
and its compiled twin (:attr:`Law.kernel`, a kernel of :mod:`qpvfs.kernels.laws`), tested
equal to the closed form and used unless the law was built on the numpy reference
(:mod:`qpvfs.compiled`).

Inputs are checked by :func:`qpvfs.validation.check_task` (real, finite, in the accepted
range, n >= 1); k = 0 rows (no feature) is a task with nothing to do: every law commands
qdot = g (main part 0, projector I), as with every h = 0. The command is always finite: a
non-finite one raises :class:`~qpvfs.errors.QpvfsError`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from qpvfs.command import Command, guarded_command
from qpvfs.compiled import compiled
from qpvfs.errors import DomainError
from qpvfs.formulations.closed_form import derived_command
from qpvfs.kernels.laws import OK
from qpvfs.task import Term
from qpvfs.validation import check_positive, check_task

__all__ = ["Law", "active_task", "binary"]


class Law:
    """Base class: parameters checked once, at construction; the command of the closed form.

    Subclasses set ``name``, ``equation``, ``defaults`` (parameter -> default value),
    extend :meth:`_check_params` for parameters beyond ``gain``, and implement
    :meth:`terms` (or :attr:`task`, a law of one task); they may implement :meth:`closed_form` (a fast path) and set
    :attr:`kernel` with :meth:`_kernel_params` (its compiled twin). ``damping_param`` names
    the parameter eta of a law whose tasks are damped by eta^2 (law (19)).
    """

    name: ClassVar[str]
    equation: ClassVar[str]
    defaults: ClassVar[dict[str, object]] = {"gain": 0.5}
    damping_param: ClassVar[str | None] = None
    #: closed forms read no Context
    needs_context: ClassVar[bool] = False
    #: ``task(J, e, h) -> Task`` of a law that is one task of unit weights (most laws): its
    #: :meth:`terms` are ``[Term(task)]``, and the formulations take it without the list
    #: (:class:`qpvfs.formulations.base.FormulatedLaw`); None for a law of several terms
    task = None
    #: the optional fast path ``closed_form(J, e, h) -> (main, projector)``: None for none
    closed_form = None
    #: the compiled closed form, ``kernel(J, e, h, g, *self._kernel_params(), qdot,
    #: secondary, projector) -> status`` (:mod:`qpvfs.kernels.laws`; a staticmethod): None for none
    kernel = None

    def __init__(self, **params):
        unknown = sorted(set(params) - set(self.defaults))
        if unknown:
            raise DomainError(
                f"law {self.name!r} has no parameter {unknown[0]!r}; "
                f"its parameters are {sorted(self.defaults)}"
            )
        self.params = {**self.defaults, **params}
        self._check_params()
        self._compiled = (self.kernel, self._kernel_params()) if self.kernel is not None and compiled() else None

    def _kernel_params(self) -> tuple:
        """The parameters :attr:`kernel` takes after (J, e, h, g)."""
        return (self.gain,)

    def _check_params(self) -> None:
        """Check the parameters and set them as attributes (here ``gain``, > 0)."""
        self.gain = check_positive("gain", self.params["gain"])

    def terms(self, J: np.ndarray, e: np.ndarray, h: np.ndarray) -> list[Term]:
        """The law at (J, e, h): qdot = sum_t main_t x_t(None) + sum_t secondary_t x_t(g),
        x_t the solution of task t (:mod:`qpvfs.formulations`); ``[Term(task)]`` of a law
        that defines :attr:`task`."""
        if self.task is None:
            raise NotImplementedError
        return [Term(self.task(J, e, h))]

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    def command(self, J, e, h=None, g=None, *, context=None) -> Command:
        """The closed-form command for Jacobian J (k, n), error e (k,), activation h (k,),
        motion g (n,); ``context`` is not read (no constraint)."""
        return self.command_unchecked(*check_task(J, e, h, g))

    def command_unchecked(self, J: np.ndarray, e: np.ndarray, h: np.ndarray, g, context=None) -> Command:
        """:meth:`command` on inputs already known valid (the closed loop's hot path).

        J (k, n), e (k,), h (k,) in [0, 1] and g (n,) or None must be finite float arrays;
        the output is still guarded: a non-finite command raises :class:`QpvfsError`.
        """
        if self._compiled is not None:
            n = J.shape[1]
            qdot, secondary, P = np.empty(n), np.empty(n), np.empty((n, n))
            if self.command_into(J, e, h, g, qdot, secondary, P):
                return Command(qdot, secondary, P)
            # declined (a non-finite command, an overflow...): the reference decides, and raises its error
        if self.closed_form is None:
            return derived_command(self, J, e, h, g)
        main, P = self.closed_form(J, e, h)
        return guarded_command(self.name, main, None if g is None else P @ g, P)

    def command_into(self, J: np.ndarray, e: np.ndarray, h: np.ndarray, g, qdot: np.ndarray,
                     secondary: np.ndarray, projector: np.ndarray) -> bool:
        """:meth:`command_unchecked` by the law's kernel, written into the caller's float
        arrays qdot (n,), secondary (n,) and projector (n, n) (the closed loop's buffers).
        False, the arrays unspecified, when no kernel is in use or it declined: then
        :meth:`command_unchecked` decides (the reference, and its error)."""
        if self._compiled is None:
            return False
        kernel, params = self._compiled
        try:
            return kernel(J, e, h, _NO_G if g is None else g, *params, qdot, secondary, projector) == OK
        except np.linalg.LinAlgError:  # gesdd refused a NaN (a diverged state) or did not converge
            return False

    def __call__(self, J, e, h=None, g=None, *, context=None) -> np.ndarray:
        return self.command(J, e, h, g).qdot


#: the kernels' g of no secondary motion (writable: a read-only array is another numba type)
_NO_G = np.empty(0)


def binary(h: np.ndarray) -> np.ndarray:
    """H^ of seed 000 Sec. IV-A: 1 where h != 0, 0 elsewhere."""
    return (h != 0.0).astype(float)


def active_task(J: np.ndarray, e: np.ndarray, h: np.ndarray):
    """(HJ, He): the varying-feature-set task of seed 000 eq. (9)."""
    return h[:, None] * J, h * e
