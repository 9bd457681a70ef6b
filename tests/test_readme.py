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


def test_readme_opens_with_the_two_setup_commands():
    first_block = re.search(r"```bash\n(.*?)```", README.read_text(), flags=re.S).group(1).splitlines()
    assert len(first_block) == 2
    assert first_block[0].endswith("qpvfs report") and first_block[1].endswith("python -m pytest")
    ci = (README.parent / ".ci" / "run").read_text()
    assert first_block[1] in ci
