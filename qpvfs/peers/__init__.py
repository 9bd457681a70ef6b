"""Peers: the libraries a user would otherwise pick, driving the same tasks as qpvfs's laws.

``pink_.py``: pink (``pin-pink``), the ``pink`` formulation of the laws that are one weighted
least-squares task (:data:`~qpvfs.peers.pink_.PINK_LAWS`), imported on first use. TSID and
placo are not run (``docs/peers.md`` says why).
"""

from qpvfs.peers.pink_ import PINK_LAWS, Pink, PinkLaw, pink_classes

__all__ = ["PINK_LAWS", "Pink", "PinkLaw", "pink_classes"]
