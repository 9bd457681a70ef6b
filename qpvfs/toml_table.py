"""Former place of :mod:`qpvfs.scenario.toml` (kept for its importers)."""

from qpvfs.scenario.toml import TomlTable, find_toml, is_file, is_number, read_toml

__all__ = ["TomlTable", "find_toml", "is_file", "is_number", "read_toml"]
