"""Bad scenario and comparison data through the loader and the ``qpvfs`` command (fuzz).

Random mutations of bundled scenarios (wrong types, missing keys, labels with separators,
NUL or ``..``, huge numbers, NaN, nested garbage, bad ``extends``, corrupted bytes) must
give a :class:`~qpvfs.errors.QpvfsError` from the library, and from ``qpvfs.cli.main``
an exit status 1 or 2 with one line on stderr and no traceback; nothing is ever written
outside ``--out``. Horizons are 3 iterations, so the suite runs in seconds.
"""

import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fuzz_settings

from qpvfs.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main
from qpvfs.comparison import find_comparison, load_comparison
from qpvfs.errors import QpvfsError
from qpvfs.scenario import Scenario, find_scenario, load_scenario
from qpvfs.scenario.toml import read_extended, read_toml
from qpvfs.simulate import simulate

BASES = {name: read_extended(find_scenario(name)) for name in ("seed003_case1", "seed003_case2_arm7_posture", "seed000_exp1")}
COMPARISON = read_toml(find_comparison("seed003_case1"))
ESCAPE = "{root}/escaped"  # a label that is the absolute path of a file outside --out
BAD_STRINGS = ["/abs/x", "../x", "../../escaped", ESCAPE, "a/b", "a\\b", "a\0b", "..", ".", "", " ", "x" * 300,
               "nope.toml", "seed003_case1", "deg", "rad", "urdf", "classical", "proxsuite", "é", "\n"]
LEAVES = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.sampled_from([0, 1, -1, 2**63, 2**64, 10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 1e-320, 1e160, math.nan, math.inf]),
    st.text(max_size=6), st.sampled_from(BAD_STRINGS),
)
GARBAGE = st.recursive(LEAVES, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
    st.sampled_from(["kind", "label", "law", "g", "q0", "x", "", "params"]) | st.text(max_size=4), inner, max_size=3),
    max_leaves=8)


def _paths(data, prefix=()):
    """Every key path into nested dicts and lists."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        yield (*prefix, key)
        yield from _paths(value, (*prefix, key))


def _apply(data, path, op, value):
    *parents, last = path
    for key in parents:
        data = data[key]
    if op == "delete":
        del data[last]
    elif op == "scale" and isinstance(data[last], (int, float)) and not isinstance(data[last], bool):
        data[last] = data[last] * value
    else:
        data[last] = value


@st.composite
def scenarios(draw):
    """A bundled scenario's data with one to three random mutations."""
    data = json.loads(json.dumps(BASES[draw(st.sampled_from(sorted(BASES)))]))
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        kind = draw(st.sampled_from(["set", "set", "delete", "scale", "label", "extends", "top"]))
        if kind == "label":
            runs = [r for r in data.get("runs", ()) if isinstance(r, dict)] if isinstance(data.get("runs"), list) else []
            if runs:
                draw(st.sampled_from(runs))["label"] = draw(st.sampled_from(BAD_STRINGS) | GARBAGE)
        elif kind == "extends":
            data["extends"] = draw(st.sampled_from(BAD_STRINGS) | GARBAGE)
        elif kind == "top":
            data[draw(st.sampled_from(["robot", "camera", "poses", "control", "secondary", "runs", "target", "zz"]))] = draw(GARBAGE)
        elif paths:
            path = draw(st.sampled_from(paths))
            value = draw(st.sampled_from([1e300, -1e300, math.nan, math.inf, 1e-320, 1e6, -1.0, 0.0]) if kind == "scale"
                         else GARBAGE)
            _apply(data, path, kind, value)
    return data


def _toml(value) -> str:
    """``value`` as an inline TOML value (None: left out); JSON string escapes are TOML's."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)  # beyond 64 bits: invalid TOML, a file error too
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value if v is not None) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items() if v is not None) + "}"


def _toml_file(data: dict) -> str:
    return "".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in data.items() if v is not None)


def _format_labels(data, root: Path):
    """The ESCAPE label made absolute, pointing into ``root``."""
    if isinstance(data, dict):
        return {k: _format_labels(v, root) for k, v in data.items()}
    if isinstance(data, list):
        return [_format_labels(v, root) for v in data]
    return data.replace("{root}", str(root)) if isinstance(data, str) else data


def _snapshot(root: Path) -> set[Path]:
    return set(root.rglob("*"))


def _run_cli(capsys, root: Path, scenario: Path):
    """``qpvfs run`` on ``scenario`` with ``--out root/work/out``; checks the conventions."""
    out = root / "work" / "out"
    before = _snapshot(root)
    status = main(["run", str(scenario), "--iterations", "3", "--out", str(out)])
    stdout, stderr = capsys.readouterr()
    assert status in (EXIT_OK, EXIT_FAILED, EXIT_USAGE)
    if status == EXIT_OK:
        assert stderr == ""
    else:
        assert len(stderr.splitlines()) <= 1 and "Traceback" not in stderr
        assert status == EXIT_FAILED and stderr == "" or re.fullmatch(r"qpvfs( run)?: error: .+\n", stderr), stderr
    assert "internal error" not in stderr and "Traceback" not in stdout
    new = _snapshot(root) - before
    assert all(p == out.parent or p == out or p.parent == out for p in new), sorted(map(str, new))
    assert all(re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]*\.npz", p.name) for p in new if p.parent == out), new
    return status


@pytest.mark.fuzz
@fuzz_settings
@given(data=scenarios())
def test_bad_scenario_data_gives_a_qpvfs_error_or_a_finite_run(data):
    try:
        scenario = load_scenario(data)
    except QpvfsError:
        return
    assert isinstance(scenario, Scenario)
    result = simulate(scenario, scenario.runs[0], 3)  # a loaded scenario runs: no exception escapes
    assert result.status in ("converged", "max_iterations", "diverged")
    assert np.isfinite(result.trajectory["qdot"]).all() and np.isfinite(result.final_error)


@pytest.mark.fuzz
@fuzz_settings
@given(data=scenarios())
def test_bad_scenario_files_through_the_cli_exit_non_zero_with_one_line(data, capsys):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "in").mkdir()
        scenario = root / "in" / "s.toml"
        scenario.write_text(_toml_file(_format_labels(data, root)), encoding="utf-8", errors="surrogatepass")
        _run_cli(capsys, root, scenario)


@pytest.mark.fuzz
@fuzz_settings
@given(name=st.sampled_from(sorted(BASES)), cuts=st.lists(st.tuples(st.floats(0, 1), st.binary(max_size=4)),
                                                          min_size=1, max_size=3))
def test_corrupted_scenario_bytes_through_the_cli(name, cuts, capsys):
    """Bytes inserted anywhere in a bundled file (invalid UTF-8, broken TOML, odd values)."""
    text = find_scenario(name).read_bytes()
    for where, insert in cuts:
        i = int(where * len(text))
        text = text[:i] + insert + text[i + 1:]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "in").mkdir()
        (root / "in" / "s.toml").write_bytes(text.replace(b"extends = \"", b"extends = \"" + str(find_scenario(name).parent).encode() + b"/"))
        _run_cli(capsys, root, root / "in" / "s.toml")


@pytest.mark.fuzz
@fuzz_settings
@given(path=st.sampled_from(list(_paths(COMPARISON))), value=GARBAGE)
def test_bad_comparison_data_gives_a_qpvfs_error(path, value):
    data = json.loads(json.dumps(COMPARISON))
    _apply(data, path, "set", value)
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "c.toml"
        file.write_text(_toml_file(data), encoding="utf-8", errors="surrogatepass")
        try:
            load_comparison(file)
        except QpvfsError:
            pass
