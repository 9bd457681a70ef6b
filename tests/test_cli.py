"""The ``qpvfs`` command's conventions: exit statuses, one-line errors, Ctrl-C, --traceback."""

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qpvfs import __version__
from qpvfs.cli import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, main
from qpvfs.compiled import COMPILING_MESSAGE
from qpvfs.errors import SolverError
from qpvfs.scenario import RunSpec, find_scenario

CASE1 = str(find_scenario("seed003_case1"))


def _run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def _one_error_line(err: str) -> str:
    """The one line of ``err``, beside the notice of a first compilation (a child process on
    a cold kernel cache, as on a fresh clone, says it compiles: qpvfs.compiled)."""
    lines = err.replace(COMPILING_MESSAGE + "\n", "", 1).splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        ([], r"^qpvfs: error: the following arguments are required: command \(see 'qpvfs --help'\)$"),
        (["fly"], r"^qpvfs: error: argument command: invalid choice: 'fly'"),
        (["run"], r"^qpvfs run: error: the following arguments are required: scenario \(see 'qpvfs run --help'\)$"),
        (["run", "seed003_case1", "--iterations", "0"], r"^qpvfs run: error: argument --iterations: expected an integer >= 1"),
        (["run", "seed003_case1", "--bogus"], r"^qpvfs: error: unrecognized arguments: --bogus"),
        (["run", "nope"], r"^qpvfs: error: no scenario file 'nope'; bundled scenarios: seed000_exp1"),
        (["run", "seed003_case1", "--law", "pid"], r"^qpvfs: error: scenario 'seed003_case1' has no run named \['pid'\]"),
        (["report", "nope"], r"^qpvfs: error: no comparison file 'nope'; bundled comparisons: "),
    ],
)
def test_a_usage_or_input_error_is_one_line_and_exit_status_2(capsys, argv, line):
    status, out, err = _run(capsys, *argv)
    assert status == EXIT_USAGE and out == ""
    assert re.search(line, _one_error_line(err))


def test_out_pointing_at_a_file_is_refused_before_any_run(capsys, tmp_path, monkeypatch):
    from qpvfs import simulate as module

    monkeypatch.setattr(module, "simulate", lambda *args: pytest.fail("ran before checking --out"))
    (tmp_path / "file").write_text("keep")
    for command in (["run", "seed003_case1"], ["report", "seed003_case1"]):
        status, _, err = _run(capsys, *command, "--out", str(tmp_path / "file"))
        assert status == EXIT_USAGE
        assert _one_error_line(err) == f"qpvfs: error: out '{tmp_path / 'file'}': expected a folder; found a file"
    status, _, err = _run(capsys, "run", "seed003_case1", "--out", str(tmp_path / "file" / "sub"))
    assert status == EXIT_USAGE and "cannot create or write to this folder (Not a directory)" in _one_error_line(err)
    status, _, err = _run(capsys, "bench", "--out", str(tmp_path))
    assert status == EXIT_USAGE and _one_error_line(err).endswith("expected a file name; found a folder")
    assert (tmp_path / "file").read_text() == "keep"


def test_a_label_escaping_the_output_folder_is_refused_and_nothing_is_written(capsys, tmp_path):
    """Issue 9: a label "../x" or "/abs/x" made `qpvfs run --out D` write outside D."""
    victim = tmp_path / "x.npz"
    victim.write_text("keep")
    for label in ("../x", str(tmp_path / "x"), "a/b"):
        scenario = tmp_path / "s.toml"
        scenario.write_text(f'extends = "{CASE1}"\n[[runs]]\nlabel = "{label}"\nlaw = "classical"\n')
        status, _, err = _run(capsys, "run", str(scenario), "--out", str(tmp_path / "out"), "--iterations", "3")
        assert status == EXIT_USAGE
        assert _one_error_line(err).startswith("qpvfs: error: s.toml: key 'runs[0].label': expected a run label")
    assert victim.read_text() == "keep" and sorted(p.name for p in tmp_path.iterdir()) == ["s.toml", "x.npz"]


def test_a_run_that_fails_exits_1_and_says_why(capsys, tmp_path, monkeypatch):
    class Infeasible:
        needs_context = False

        def command_unchecked(self, *args):
            raise SolverError("the QP is infeasible")

    monkeypatch.setattr(RunSpec, "build_law", lambda run: Infeasible())
    status, out, err = _run(capsys, "run", "seed003_case1", "--law", "norm", "--out", str(tmp_path))
    assert status == EXIT_FAILED and err == ""
    assert "diverged" in out and "norm: iteration 0: the QP is infeasible" in out
    assert np.load(tmp_path / "norm.npz")["status"] == "diverged"


def test_success_exits_0(capsys, tmp_path):
    status, out, err = _run(capsys, "run", "seed003_case1", "--law", "norm", "--iterations", "3", "--out", str(tmp_path))
    assert (status, err) == (EXIT_OK, "") and [p.name for p in tmp_path.iterdir()] == ["norm.npz"]
    assert _run(capsys, "--version")[:2] == (EXIT_OK, f"qpvfs {__version__}\n")


def test_help_documents_the_conventions(capsys):
    status, out, _ = _run(capsys, "--help")
    assert status == EXIT_OK
    text = " ".join(out.split())
    assert ("exit status: 0 success; 1 a run failed (a closed loop diverged, a solver failed) or an internal error; "
            "2 a usage or input error") in text
    assert "130 interrupted (Ctrl-C)" in text and "--traceback (or QPVFS_TRACEBACK=1)" in text
    assert "exit status: 0 success" in _run(capsys, "run", "--help")[1]


def test_ctrl_c_exits_130_with_one_line_and_no_partial_file(capsys, tmp_path, monkeypatch):
    from qpvfs import simulate as module

    real, runs = module.simulate, []

    def interrupted_in_the_second_run(*args, **kwargs):
        runs.append(1)
        if len(runs) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(module, "simulate", interrupted_in_the_second_run)
    status, _, err = _run(capsys, "run", "seed003_case1", "--iterations", "3", "--out", str(tmp_path))
    assert status == EXIT_INTERRUPTED and _one_error_line(err) == "qpvfs: interrupted (Ctrl-C)"
    assert [p.name for p in tmp_path.iterdir()] == ["norm.npz"]  # the first run's, complete
    assert np.load(tmp_path / "norm.npz")["qdot"].shape == (3, 6)


def test_a_bug_is_one_line_exit_1_and_traceback_on_request(capsys, monkeypatch):
    from qpvfs import commands

    def bug(*args):
        raise TypeError("unsupported operand")

    monkeypatch.setattr(commands, "load_scenario", bug)
    status, _, err = _run(capsys, "run", "seed003_case1")
    assert status == EXIT_FAILED and _one_error_line(err) == (
        "qpvfs: internal error: TypeError: unsupported operand (please report it with the output of --traceback)")
    for argv, env in ((["--traceback", "run", "seed003_case1"], "0"), (["run", "seed003_case1", "--traceback"], ""),
                      (["run", "seed003_case1"], "1")):
        monkeypatch.setenv("QPVFS_TRACEBACK", env)
        status, _, err = _run(capsys, *argv)
        assert status == EXIT_FAILED and err.startswith("Traceback (most recent call last):\n")
        assert 'in bug\n    raise TypeError("unsupported operand")' in err
        assert err.endswith("qpvfs: internal error: TypeError: unsupported operand "
                            "(please report it with the output of --traceback)\n")


def test_a_multi_line_message_is_printed_on_one_line(capsys, monkeypatch):
    from qpvfs import commands
    from qpvfs.errors import ScenarioError

    monkeypatch.setattr(commands, "load_scenario", lambda name: (_ for _ in ()).throw(ScenarioError("a\n  b\tc")))
    assert _run(capsys, "run", "x")[::2] == (EXIT_USAGE, "qpvfs: error: a b c\n")


# ---- real processes ---------------------------------------------------------------------

def _qpvfs(*argv, cwd, **kwargs):
    return subprocess.run([sys.executable, "-m", "qpvfs", *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=120, **kwargs)


def test_a_process_with_bad_input_exits_2_with_one_line(tmp_path):
    done = _qpvfs("run", "nope", cwd=tmp_path)
    assert done.returncode == EXIT_USAGE and done.stdout == ""
    assert _one_error_line(done.stderr).startswith("qpvfs: error: no scenario file 'nope'")
    assert list(tmp_path.iterdir()) == []


def test_a_process_given_a_garbage_urdf_prints_one_line_and_no_cpp_diagnostics(tmp_path):
    (tmp_path / "bad.urdf").write_text("<robot")
    (tmp_path / "s.toml").write_text(f'extends = "{CASE1}"\n[robot]\nkind = "urdf"\nurdf = "bad.urdf"\n')
    done = _qpvfs("run", "s.toml", "--out", "out", cwd=tmp_path)
    assert done.returncode == EXIT_USAGE
    line = _one_error_line(done.stderr)
    assert line.startswith("qpvfs: error: s.toml: key 'robot.urdf': urdf ") and "(urdfdom: Error=XML_ERROR" in line
    assert "model.cpp" not in done.stderr and sorted(p.name for p in tmp_path.iterdir()) == ["bad.urdf", "s.toml"]


def test_the_installed_script_runs_a_scenario(tmp_path):
    script = Path(sys.executable).with_name("qpvfs")
    if not script.is_file():
        pytest.skip("no qpvfs script next to this Python")
    done = subprocess.run([str(script), "run", "seed003_case1", "--law", "classical", "--iterations", "3",
                           "--out", "out"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    quiet = done.stderr.replace(COMPILING_MESSAGE + "\n", "", 1)  # said where a kernel is not cached yet
    assert (done.returncode, quiet) == (EXIT_OK, "")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["classical.npz", "classical_gain_norm.npz"]


def _default_sigint() -> None:
    """In the child, before exec: Ctrl-C's default disposition. A test runner started in the
    background of a non-interactive shell ignores SIGINT, its children inherit that, and
    Python then leaves SIGINT ignored (as a program in such a background job should)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_stops_a_process_with_130_and_no_partial_file(tmp_path):
    process = subprocess.Popen([sys.executable, "-m", "qpvfs", "run", "seed003_case2", "--law", "norm",
                                "--iterations", "1000000", "--out", "out"],
                               cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=_default_sigint)
    deadline = time.monotonic() + 60
    while not (tmp_path / "out").is_dir() and time.monotonic() < deadline:  # --out is made before the run
        time.sleep(0.05)
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == EXIT_INTERRUPTED and _one_error_line(err) == "qpvfs: interrupted (Ctrl-C)"
    assert list((tmp_path / "out").iterdir()) == []


def _short_scenario(tmp_path: Path, iterations: int = 5) -> Path:
    path = tmp_path / "my_scenario.toml"
    path.write_text(f'extends = "{CASE1}"\ndescription = "Case 1, short"\n\n[control]\niterations = {iterations}\n')
    return path


def test_report_accepts_a_scenario_file_with_default_figures(capsys, tmp_path):
    status, out, err = _run(capsys, "report", str(_short_scenario(tmp_path)), "--out", str(tmp_path / "out"))
    assert (status, err) == (EXIT_OK, "")
    folder = tmp_path / "out" / "my_scenario"
    figures = sorted(p.name for p in folder.glob("*.png"))
    assert figures == ["acceleration.png", "activation.png", "error.png", "image.png", "velocity.png"]  # no g here
    assert "| norm | norm | closed_form |" in (folder / "report.md").read_text()


def test_report_says_how_to_write_a_comparison_file_for_a_file_that_is_neither(capsys, tmp_path):
    path = tmp_path / "half.toml"
    path.write_text('description = "a scenario without its robot"\n')
    status, _, err = _run(capsys, "report", str(path), "--out", str(tmp_path / "out"))
    assert status == EXIT_USAGE
    assert re.match(r"^qpvfs: error: half\.toml: expected a comparison file \(with a 'scenario' key naming the "
                    r"scenario to run, e\.g\. scenario = \"seed000_exp1\" or a path relative to the file; see "
                    r"docs/comparisons\.md\) or a scenario file; it is neither \(half\.toml: key 'poses'", _one_error_line(err))


def test_report_progress_is_one_line_per_step_with_its_time_when_not_a_terminal(tmp_path, monkeypatch):
    import io

    from rich.console import Console

    import qpvfs.report.index as index

    scenario = _short_scenario(tmp_path)
    monkeypatch.setattr(index, "bundled_comparisons", lambda: [(str(scenario), "")])
    monkeypatch.setattr(index, "write_table1_report", lambda out, env: {"comparison": "table1", "description": "",
                                                                         "finding": "measured"})
    monkeypatch.setattr(index, "write_stack_table1_report", lambda out, env: {
        "comparison": "stack_table1", "description": "", "finding": "measured"})
    buffer = io.StringIO()
    index.report(None, tmp_path / "out", Console(file=buffer, force_terminal=False, width=300))
    lines = buffer.getvalue().splitlines()
    assert lines[0] == "1 comparisons, 5 runs, then Table I and the summary"
    assert [re.sub(r"\(\d+\.\d s\)", "(T s)", line.split(":")[0]) for line in lines[1:5]] == [
        "my_scenario (T s)", "table1 (T s)", "stack_table1 (T s)", "summary (T s)"]
    assert re.fullmatch(r"wrote 4 reports and .*README\.md \(\d+ s\)", lines[5]) and len(lines) == 6
    timings = (tmp_path / "out" / "timings.md").read_text()
    assert all(f"| {step} |" in timings for step in ("my_scenario", "table1", "stack_table1", "summary", "total"))


def test_classify_prints_full_verdicts_and_marks_mismatches_in_text(capsys, monkeypatch):
    import qpvfs.report

    cell = {"rate": 2.5e11, "verdict": "discontinuous", "paper": "discontinuous"}
    measured = {"closed_form": {"no_approx": {"fully_redundant": {**cell, "verdict": "continuous", "rate": 0.8}},
                                "dls": {"non_redundant": cell}},
                "hqp/proxsuite": {"dls": {"error": "damping below what the backend resolves"}}}
    monkeypatch.setattr(qpvfs.report, "table1", lambda: measured)
    status, out, err = _run(capsys, "classify")
    assert (status, err) == (EXIT_OK, "")
    lines = out.splitlines()
    assert re.fullmatch(r"no_approx +fully_redundant +continuous +8\.00e-01 +discontinuous +DIFFERS", lines[2])
    assert re.fullmatch(r"dls +non_redundant +discontinuous +2\.50e\+11 +discontinuous +same", lines[3])
    assert "dls: not run on hqp/proxsuite: damping below what the backend resolves" in lines
    assert lines[-1] == "1 verdicts differ from the paper's Table I (marked DIFFERS)"


def test_a_dead_sweep_worker_is_a_failed_run_not_an_input_error(capsys, monkeypatch):
    from qpvfs.errors import WorkerError
    from qpvfs.sweep import command

    def died(*args, **kwargs):
        raise WorkerError("a joblib worker process died while running a batch; the 4 of 8 samples done are kept")

    monkeypatch.setattr(command, "run_sweep", died)
    status, _, err = _run(capsys, "sweep", "seed000_exp1")
    assert status == EXIT_FAILED and _one_error_line(err) == (
        "qpvfs: error: a joblib worker process died while running a batch; the 4 of 8 samples done are kept")
