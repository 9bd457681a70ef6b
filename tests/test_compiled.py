"""The switch between the compiled kernels and the numpy reference."""

import os
import signal
import subprocess
import sys

import pytest

from qpvfs.compiled import KERNELS_ENV, compiled, numpy_reference


def _choice_in_a_new_process(value: str) -> subprocess.CompletedProcess:
    env = {**os.environ, KERNELS_ENV: value}
    code = "from qpvfs.compiled import compiled; print(compiled())"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


@pytest.mark.parametrize(("value", "expected"), [("numba", "True"), ("numpy", "False"), (" NumPy ", "False"), ("", "True")])
def test_the_environment_variable_selects_the_kernels(value, expected):
    assert _choice_in_a_new_process(value).stdout.strip() == expected


def test_an_unknown_choice_is_a_named_error():
    run = _choice_in_a_new_process("fortran")
    assert run.returncode != 0
    assert "DomainError: QPVFS_KERNELS must be one of ['numba', 'numpy']; got 'fortran'" in run.stderr


def test_numpy_reference_selects_the_reference_for_its_block_only():
    before = compiled()
    with numpy_reference():
        assert compiled() is False
    assert compiled() is before
    with pytest.raises(RuntimeError), numpy_reference():
        raise RuntimeError
    assert compiled() is before


def _python(code: str, cache, **env) -> subprocess.Popen:
    """A child process running ``code`` with numba's cache in ``cache`` (empty: every
    kernel compiles), SIGINT at its default disposition (a background job, as CI runs the
    suite, would hand down an ignored one, which Python keeps)."""
    environ = {**os.environ, "NUMBA_CACHE_DIR": str(cache), **env}
    return subprocess.Popen([sys.executable, "-c", code], env=environ, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


HELD = """
import signal
from numba.core import event
from qpvfs.compiled import jit

@jit
def f(x):
    return x + 1.0

class Interrupting(event.Listener):  # Ctrl-C as numba starts compiling
    def on_start(self, data):
        signal.raise_signal(signal.SIGINT)
    def on_end(self, data):
        pass

listener = Interrupting()
event.register("numba:compile", listener)
try:
    f(1.0)
except KeyboardInterrupt:
    print("interrupted", f.signatures)
event.unregister("numba:compile", listener)
print("next", f(2.0))
"""


def test_ctrl_c_during_a_compilation_stops_the_call_once_the_kernel_is_compiled(tmp_path):
    """Issue 23: a KeyboardInterrupt inside numba's compilation could land in an llvmlite
    callback, which swallowed it, and the call failed with RuntimeError "no compiled object
    yet". Ctrl-C is held while the compiler lock is: the call stops right after the kernel
    compiles (its signature is there), and the next call works."""
    script = tmp_path / "held.py"  # numba caches a function of a file only
    script.write_text(HELD)
    child = _python(f"exec(compile(open({str(script)!r}).read(), {str(script)!r}, 'exec'))", tmp_path / "cache")
    out, err = child.communicate(timeout=300)
    assert child.returncode == 0, err
    assert out.splitlines() == ["interrupted [(float64,)]", "next 3.0"]


def test_two_processes_compiling_into_an_empty_cache_both_succeed(tmp_path):
    """A sweep with --jobs 2 on a fresh install: two processes compile the same kernels into
    one empty cache at once; both give the same command, and a third loads them."""
    code = ("import numpy as np; from qpvfs.laws import get_law; "
            "J = np.arange(12.0).reshape(4, 3) % 5 + np.eye(4, 3); "
            "print(get_law('continuous').command(J, np.ones(4), np.array([1, .5, .2, 1])).qdot.tolist())")
    children = [_python(code, tmp_path) for _ in range(2)]
    results = [child.communicate(timeout=600) for child in children]
    assert [child.returncode for child in children] == [0, 0], [err for _, err in results]
    assert results[0][0] == results[1][0] and results[0][0].startswith("[")
    third = _python(code, tmp_path)
    out, err = third.communicate(timeout=300)
    assert third.returncode == 0 and out == results[0][0], err
    assert err == ""  # every kernel loaded from the cache: no compilation said
