"""Reading one TOML parameter file, with errors that name the file, the key and the rule.

:class:`TomlFile` is the shared plumbing of every file loader in :mod:`mavctl.model.loader`
(airframe, gains, service settings): it reads and parses the file, rejects unknown and
missing keys (with a "did you mean" hint for a typo), checks the TOML types (a bool is never
a number, every number is finite) and builds :class:`ParamsError` messages of the one form
``"path: key: rule"``. Keys are dotted, with 0-based list indices: ``actuator.f_max_N``,
``rotors[3].spin``, ``attitude.G2[1]``. The value rules themselves (the paper's conditions,
the caps, the airframe's ranges) are :mod:`mavctl.model.schema`'s.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mavctl.core.config import Vec3

__all__ = ["ParamsError", "TomlFile", "describe", "join_key"]


class ParamsError(ValueError):
    """A parameter file is missing, unreadable or breaks a rule; the message says which."""


def join_key(prefix: str, key: str) -> str:
    """The dotted key of ``key`` inside the table ``prefix`` ("" at the top level)."""
    return f"{prefix}.{key}" if prefix else key


def describe(value: Any) -> str:
    """A short "type repr" of a value for an error message (at most about 60 characters)."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


class TomlFile:
    """Error reporting and typed access for one file being loaded."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, key: str, rule: str) -> ParamsError:
        return ParamsError(f"{self.path}: {key}: {rule}")

    def read(self) -> dict[str, Any]:
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            raise ParamsError(f"{self.path}: cannot read file: no such file") from None
        except IsADirectoryError:
            raise ParamsError(f"{self.path}: cannot read file: is a directory") from None
        except OSError as exc:
            raise ParamsError(f"{self.path}: cannot read file: {exc.strerror or exc}") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ParamsError(f"{self.path}: cannot read file: not UTF-8 ({exc})") from None
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParamsError(f"{self.path}: TOML syntax error: {exc}") from None

    # -- structure

    def keys(
        self,
        table: dict[str, Any],
        prefix: str,
        expected: Iterable[str],
        optional: Iterable[str] = (),
    ) -> None:
        """Reject unknown keys (first, so a typo is named as such), then missing ones
        (keys in ``optional`` may be absent)."""
        required = tuple(expected)
        expected = required + tuple(optional)
        for key in table:
            if key not in expected:
                hint = difflib.get_close_matches(key, expected, n=1)
                did_you_mean = f"; did you mean {hint[0]!r}?" if hint else ""
                raise self.error(
                    join_key(prefix, key),
                    f"unknown key (expected one of: {', '.join(expected)}){did_you_mean}",
                )
        for key in required:
            if key not in table:
                raise self.error(join_key(prefix, key), "missing key")

    def table(self, key: str, value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table (got {describe(value)})")
        return value

    def array_of_tables(self, key: str, value: Any) -> list[dict[str, Any]]:
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, f"must be an array of tables [[{key}]] (got {describe(value)})")
        return value

    # -- scalars

    def string(self, key: str, value: Any) -> str:
        if not isinstance(value, str):
            raise self.error(key, f"must be a string (got {describe(value)})")
        if not value.strip():
            raise self.error(key, "must be a non-empty string")
        return value

    def number(self, key: str, value: Any) -> float:
        if isinstance(value, bool):
            raise self.error(key, f"must be a number, not a bool (got {value!r})")
        if not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number (got {describe(value)})")
        x = float(value)
        if not math.isfinite(x):
            raise self.error(key, f"must be finite (got {x})")
        return x

    def integer(self, key: str, value: Any) -> int:
        """A TOML integer (a float such as 2.0, or a bool, is refused)."""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer (got {describe(value)})")
        return value

    def vec3(self, key: str, value: Any) -> Vec3:
        if not isinstance(value, list) or len(value) != 3:
            raise self.error(key, f"must be a list of exactly 3 numbers (got {describe(value)})")
        x, y, z = (self.number(f"{key}[{i}]", v) for i, v in enumerate(value))
        return (x, y, z)
