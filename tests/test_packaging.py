"""The package list of pyproject.toml names every package of the tree (an installed, not
editable, qpvfs would miss a subpackage left out of it)."""

from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_installed():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "qpvfs").rglob("__init__.py")}
    assert found | {"qpvfs.comparisons"} == listed
