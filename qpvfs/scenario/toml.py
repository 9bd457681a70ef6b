"""Reading TOML files: typed look-ups in a parsed table, whose errors name the file, the
key, the expected type and the value found (scenario and comparison files), and the
``extends`` chain of a scenario file."""

from __future__ import annotations

import math
import sys
from os import PathLike
from pathlib import Path

import numpy as np

from qpvfs.errors import ScenarioError, UnknownNameError
from qpvfs.validation import MAX_MAGNITUDE

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["TomlTable", "find_toml", "is_file", "is_number", "read_extended", "read_toml"]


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

        self._check_magnitude(key)
        return float(self.get(key, f"a number{bound}", test, default))

    def string(self, key: str, choices=None, default=_REQUIRED) -> str:
        expected = f"one of {list(choices)}" if choices else "a string"
        return self.get(key, expected, lambda v: isinstance(v, str) and (not choices or v in choices), default)

    def vector(self, key: str, size: int | None = None, default=_REQUIRED):
        def test(v):
            return isinstance(v, list) and all(map(is_number, v)) and (size is None or len(v) == size)

        self._check_magnitude(key)
        value = self.get(key, f"a list of {size or 'n'} numbers", test, default)
        return None if value is None else tuple(float(x) for x in value)

    def _check_magnitude(self, key: str) -> None:
        """Refuse a number (or a list's) beyond :data:`~qpvfs.validation.MAX_MAGNITUDE`, the
        library's accepted range: found at load time, not as a run diverging at iteration 0."""
        value = self.data.get(key)
        numbers = value if isinstance(value, list) else [value]
        if any(is_number(x) and abs(x) > MAX_MAGNITUDE for x in numbers):
            what = "numbers" if isinstance(value, list) else "a number"
            raise self.fail(key, f"{what} of magnitude at most {MAX_MAGNITUDE:g} (MAX_MAGNITUDE)", value)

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


_REPLACED_WHOLE = ("secondary", "runs")


def _merge(base: dict, override: dict) -> dict:
    """``override`` on top of ``base``, key by key in tables; ``[secondary]``, the
    ``[[runs]]`` list and a ``[robot]`` that changes the robot kind are replaced whole
    (the base's keys of another kind, q0 of an arm, say, do not apply)."""
    out = dict(base)
    for key, value in override.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict) and key not in _REPLACED_WHOLE
        if nested and key == "robot" and value.get("kind", out[key].get("kind")) != out[key].get("kind"):
            nested = False
        out[key] = _merge(out[key], value) if nested else value
    return out


def read_extended(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The TOML data of ``path``, with its ``extends`` chain merged in."""
    if path in seen:
        raise ScenarioError(f"{path.name}: key 'extends': expected no cycle; found {[p.name for p in seen]}")
    data = read_toml(path)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not is_file(path.parent / base):
        raise ScenarioError(f"{path.name}: key 'extends': expected the path of a scenario file "
                            f"(relative to {path.parent}); found {base!r}")
    return _merge(read_extended((path.parent / base).resolve(), (*seen, path)), data)
