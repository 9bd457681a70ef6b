"""Declarative TOML scenarios -> camera, target, robot, secondary task and runs.

``files.py`` holds the bundled folders (:data:`SCENARIOS_DIR`, ``comparisons/scenarios/``)
and finds files by name (``seed000_exp1``) or path; ``toml.py`` reads TOML (typed look-ups,
``extends``); ``specs.py`` holds what a file describes (:class:`Scenario`, :class:`RunSpec`,
...) and builds the robot, features, secondary motion and laws; ``load.py`` parses and
validates (:func:`load_scenario`). The file format is in ``docs/scenarios.md``.
"""

from qpvfs.scenario.files import COMPARISONS_DIR, SCENARIOS_DIR, bundled_scenarios, find_scenario
from qpvfs.scenario.load import MAX_DT, load_scenario, parse_runs
from qpvfs.scenario.specs import RobotSpec, RunSpec, Scenario, SecondarySpec

__all__ = [
    "COMPARISONS_DIR",
    "MAX_DT",
    "SCENARIOS_DIR",
    "RobotSpec",
    "RunSpec",
    "Scenario",
    "SecondarySpec",
    "bundled_scenarios",
    "find_scenario",
    "load_scenario",
    "parse_runs",
]
