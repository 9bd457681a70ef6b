"""qpvfs: varying-feature-set control laws and their convex reformulations.

The papers' operators are importable from the top level; the laws live in
:mod:`qpvfs.laws` (``get_law``, ``LAWS``).
"""

from qpvfs.activation import adaptive_gain, border_activation, switching_weight, transient
from qpvfs.errors import (
    BackendError,
    BufferTooLargeError,
    DomainError,
    QpvfsError,
    ScenarioError,
    ShapeError,
    SolverError,
    UnknownNameError,
    WorkerError,
)
from qpvfs.operators import (
    continuous_inverse,
    continuous_inverse_reference,
    coupling_matrices,
    damped_pinv,
    norm_projector,
    pinv,
    projector,
    switched_projector,
)

__version__ = "0.1.0"

__all__ = [
    "BackendError",
    "BufferTooLargeError",
    "DomainError",
    "QpvfsError",
    "ScenarioError",
    "ShapeError",
    "SolverError",
    "UnknownNameError",
    "WorkerError",
    "__version__",
    "adaptive_gain",
    "border_activation",
    "continuous_inverse",
    "continuous_inverse_reference",
    "coupling_matrices",
    "damped_pinv",
    "norm_projector",
    "pinv",
    "projector",
    "switched_projector",
    "switching_weight",
    "transient",
]
