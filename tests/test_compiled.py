"""The switch between the compiled kernels and the numpy reference."""

import os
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
