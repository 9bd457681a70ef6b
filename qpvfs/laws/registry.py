"""The law registry: :data:`LAWS`, the :func:`register_law` decorator, and :data:`SHORTHANDS`.

A shorthand is a law with constraints under one name, with its own parameters (a QP
formulation is needed): ``decrease`` (no task, g projected on the error decrease),
``visibility`` and ``joint_limits`` (the classical law (2) within the bounds).
"""

from __future__ import annotations

from typing import ClassVar

from qpvfs.constraints import ErrorDecrease, JointLimits, Visibility
from qpvfs.errors import DomainError
from qpvfs.laws.base import Law
from qpvfs.task import empty_task

__all__ = ["LAWS", "SHORTHANDS", "SecondaryOnly", "Shorthand", "register_law", "register_shorthand"]

#: name -> law class
LAWS: dict[str, type[Law]] = {}


def register_law(cls: type[Law]) -> type[Law]:
    """Class decorator: make the :class:`Law` subclass ``cls`` known by its ``name`` to
    :func:`qpvfs.laws.get_law` (every formulation) and to scenario files."""
    if not (isinstance(cls, type) and issubclass(cls, Law) and isinstance(getattr(cls, "name", None), str)):
        raise DomainError(f"register_law takes a Law subclass with a str name; got {cls!r}")
    LAWS[cls.name] = cls
    return cls


class SecondaryOnly(Law):
    """No task: qdot = g (0 without g); under constraints, g projected on them."""

    name, equation = "secondary_only", "qdot = g"
    defaults: ClassVar[dict] = {}

    def _check_params(self):
        pass

    def task(self, J, e, h):
        return empty_task(J.shape[1])


class Shorthand:
    """A law with constraints under one ``name``; ``build(params) -> (law, constraints)``
    from the parameters (``defaults`` gives their names and default values)."""

    def __init__(self, name: str, defaults: dict, build):
        self.name, self.defaults, self.build = name, defaults, build

    def __call__(self, **params):
        """(law, constraints, params): the parameters checked, in one place."""
        unknown = sorted(set(params) - set(self.defaults))
        if unknown:
            raise DomainError(f"law {self.name!r} has no parameter {unknown[0]!r}; "
                              f"its parameters are {sorted(self.defaults)}")
        params = {**self.defaults, **params}
        law, constraints = self.build(params)
        return law, tuple(constraints), params

    def __repr__(self) -> str:
        return f"Shorthand({self.name!r}, {self.defaults})"


#: name -> shorthand
SHORTHANDS: dict[str, Shorthand] = {}


def register_shorthand(shorthand: Shorthand) -> Shorthand:
    """Make ``shorthand`` known by its name (QP formulations only)."""
    SHORTHANDS[shorthand.name] = shorthand
    return shorthand


def _pick(params: dict, *keys: str) -> dict:
    return {key: params[key] for key in keys}


register_shorthand(Shorthand(
    "decrease", {"gain": 0.5},
    lambda p: (SecondaryOnly(), [ErrorDecrease(gain=p["gain"])])))
register_shorthand(Shorthand(
    "visibility", {"gain": 0.5, **Visibility.defaults},
    lambda p: (LAWS["classical"](gain=p["gain"]), [Visibility(**_pick(p, *Visibility.defaults))])))
register_shorthand(Shorthand(
    "joint_limits", {"gain": 0.5, **JointLimits.defaults},
    lambda p: (LAWS["classical"](gain=p["gain"]), [JointLimits(**_pick(p, *JointLimits.defaults))])))
