"""The README's examples run as written, so they cannot go stale."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_usage_example_runs_and_means_what_it_says():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace: dict = {}
    exec(blocks[0], namespace)
    J, h, M = namespace["J"], namespace["h"], namespace["M"]
    assert M.shape == (6, 8)
    assert np.all(np.isfinite(namespace["qdot"]))
    binary = (h > 0).astype(float)
    np.testing.assert_allclose(
        namespace["continuous_inverse"](J, binary), np.linalg.pinv(binary[:, None] * J) * binary, atol=1e-12
    )


def test_closed_loop_example_runs_and_means_what_it_says(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace: dict = {}
    exec(blocks[1], namespace)
    traj = namespace["traj"]
    assert traj["qdot"].shape == (300, 6) and namespace["result"].iterations == 300
    assert traj["error_norm"][-1] < 0.5 * traj["error_norm"][0]  # the servo is under way
    assert np.linalg.norm(traj["secondary"], axis=1).max() > 0.0  # g is realised at some point
    assert capsys.readouterr().out.startswith(namespace["result"].status)


def test_readme_opens_with_the_two_setup_commands():
    first_block = re.search(r"```bash\n(.*?)```", README.read_text(), flags=re.S).group(1).splitlines()
    assert len(first_block) == 2
    assert first_block[0].endswith("qpvfs report") and first_block[1].endswith("python -m pytest")
    ci = (README.parent / ".ci" / "run").read_text()
    assert first_block[1] in ci


def test_constraints_example_runs_and_holds_the_limits():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace: dict = {}
    exec(blocks[0], namespace)
    exec(blocks[2], namespace)
    qdot, law = namespace["qdot"], namespace["qp_law"]
    assert law.needs_context and np.all(np.abs(qdot) <= 0.5 + 1e-7)
    assert np.all(np.abs(0.04 * qdot) <= 1.0 + 1e-7)  # q = 0 stays within [-1, 1] one step ahead
    free = namespace["get_law"]("continuous", "hqp", "proxsuite")(namespace["J"], namespace["e"], namespace["h"], namespace["g"])
    assert np.abs(free).max() > 0.5  # the limits are active: without them the command exceeds them
