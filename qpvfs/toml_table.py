"""Typed look-ups in a parsed TOML table, whose errors name the file, the key, the
expected type and the value found (used by scenario and comparison files)."""

from __future__ import annotations

import math
import sys
from os import PathLike
from pathlib import Path

import numpy as np

from qpvfs.errors import ScenarioError, UnknownNameError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["TomlTable", "find_toml", "is_file", "is_number", "read_toml"]


def is_file(path) -> bool:
    """True if ``path`` names an existing regular file; False for a folder, a missing file
    or a name no file can have (a NUL byte, too long)."""
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def find_toml(name, folder: Path, kind: str) -> Path:
    """``name`` itself if it is a file, else ``folder/<name>.toml``; the error lists the
    bundled ``kind`` files (e.g. "scenario")."""
    if not isinstance(name, (str, PathLike)):
        raise ScenarioError(f"{kind} must be a bundled {kind} name or a .toml path; got {name!r}")
    path = Path(name)
    if is_file(path):
        return path.resolve()
    bundled = folder / f"{path.stem}.toml"
    if is_file(bundled):
        return bundled
    names = ", ".join(p.stem for p in sorted(folder.glob("*.toml")))
    raise UnknownNameError(f"no {kind} file {name!r}; bundled {kind}s: {names or 'none found'}")


def read_toml(path: Path) -> dict:
    """The parsed TOML file ``path``; a file that cannot be read, is not UTF-8 or is not
    valid TOML raises :class:`ScenarioError` naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read this file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path.name}: not a UTF-8 text file (byte {err.start}: {err.reason})") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path.name}: not valid TOML: {err}") from None

_REQUIRED = object()


class TomlTable:
    """A TOML table being read: typed look-ups whose errors name file and key."""

    def __init__(self, data: dict, where: str, source: str):
        self.data, self.where, self.source = data, where, source

    def fail(self, key: str, expected: str, found) -> ScenarioError:
        return ScenarioError(f"{self.source}: key '{self.where}{key}': expected {expected}; found {found!r}")

    def check_keys(self, allowed) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.fail(key, f"one of the keys {sorted(allowed)}", key)

    def get(self, key: str, expected: str, test, default=_REQUIRED):
        if key not in self.data:
            if default is _REQUIRED:
                raise self.fail(key, expected, "nothing (missing key)")
            return default
        value = self.data[key]
        if not test(value):
            raise self.fail(key, expected, value)
        return value

    def number(self, key: str, default=_REQUIRED, minimum: float = -np.inf, strict: bool = False,
               maximum: float = np.inf) -> float:
        """A finite number >= ``minimum`` (> with ``strict``) and <= ``maximum``."""
        bound = f" > {minimum}" if strict else (f" >= {minimum}" if minimum > -np.inf else "")
        bound += f" and <= {maximum:g}" if maximum < np.inf else ""

        def test(v):
            return is_number(v) and (v > minimum if strict else v >= minimum) and v <= maximum

        return float(self.get(key, f"a number{bound}", test, default))

    def string(self, key: str, choices=None, default=_REQUIRED) -> str:
        expected = f"one of {list(choices)}" if choices else "a string"
        return self.get(key, expected, lambda v: isinstance(v, str) and (not choices or v in choices), default)

    def vector(self, key: str, size: int | None = None, default=_REQUIRED):
        def test(v):
            return isinstance(v, list) and all(map(is_number, v)) and (size is None or len(v) == size)

        value = self.get(key, f"a list of {size or 'n'} numbers", test, default)
        return None if value is None else tuple(float(x) for x in value)

    def table(self, key: str, default=_REQUIRED) -> TomlTable:
        value = self.get(key, "a table", lambda v: isinstance(v, dict), default)
        return TomlTable(value, f"{self.where}{key}.", self.source)


def is_number(value) -> bool:
    """A finite int or float (not a bool) that a float holds: an int beyond ~1.8e308 is not."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False
