"""``qpvfs report`` and ``qpvfs classify``: run comparisons and write Markdown reports.

For each comparison, ``DIR/<name>/`` receives ``report.md`` (header, metrics table,
figures), ``metrics.json``, ``metrics.csv`` and the PNG figures
(:mod:`~qpvfs.report.comparison`). ``DIR/table1/`` holds the measured Table I
(:mod:`~qpvfs.report.table_i`), ``DIR/stack_table1/`` the Table I of a stack of tasks
(:mod:`~qpvfs.report.stack_table_i`), ``DIR/summary/`` every run normalised to the best of each
comparison (:mod:`~qpvfs.report.summary`), ``DIR/peers/`` qpvfs against pink on the four
peer comparisons (:mod:`~qpvfs.report.peers`), and ``DIR/README.md`` indexes them with one line of
findings each (:mod:`~qpvfs.report.index`). Tables and their columns (from the metrics
registry) are in :mod:`~qpvfs.report.tables`, the header's environment in
:mod:`~qpvfs.report.io`, the figures in :mod:`~qpvfs.report.figures`.
"""

from qpvfs.report.comparison import finding, write_comparison_report
from qpvfs.report.index import report
from qpvfs.report.io import environment
from qpvfs.report.peers import write_peers_report
from qpvfs.report.stack_table_i import write_stack_table1_report
from qpvfs.report.summary import write_summary_report
from qpvfs.report.table_i import TABLE_I_FORMULATIONS, table1, write_table1_report
from qpvfs.report.tables import columns, metrics_rows

__all__ = [
    "COLUMNS",
    "TABLE_I_FORMULATIONS",
    "columns",
    "environment",
    "finding",
    "metrics_rows",
    "report",
    "table1",
    "write_comparison_report",
    "write_peers_report",
    "write_stack_table1_report",
    "write_summary_report",
    "write_table1_report",
]


def __getattr__(name: str):
    if name == "COLUMNS":  # computed on access, so that it follows the metrics registry
        return columns()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
