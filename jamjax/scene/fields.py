"""The value checks of a scene and of a microscope: each returns the checked value or raises
:class:`SceneError` with one line naming the field, the value and what is allowed; and the
TOML spelling of a value (``Scene.to_toml``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["SceneError", "is_number", "number", "integer", "choice", "boolean", "number_list",
           "display_name", "toml_value"]


class SceneError(ValueError):
    """A scene value that is not allowed. The message is one line naming the field."""


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(field: str, v: Any, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = True, hi_open: bool = True, what: str = "") -> float:
    """A finite real in (lo, hi) (open or closed ends); returns it as float."""
    if not is_number(v):
        raise SceneError(f"{field} = {v!r}: expected a number{what}, got {type(v).__name__}")
    try:
        x = float(v)
    except OverflowError:  # an int beyond float range
        x = math.inf
    if not math.isfinite(x):
        raise SceneError(f"{field} = {v!r}: must be a finite number{what}")
    lo_bad = lo is not None and (x <= lo if lo_open else x < lo)
    hi_bad = hi is not None and (x >= hi if hi_open else x > hi)
    if lo_bad or hi_bad:
        left = "(" if lo_open or lo is None else "["
        right = ")" if hi_open or hi is None else "]"
        lo_text = "-inf" if lo is None else f"{lo:g}"
        hi_text = "inf" if hi is None else f"{hi:g}"
        rng = f"{left}{lo_text}, {hi_text}{right}"
        raise SceneError(f"{field} = {v!r}: must be in {rng}{what}")
    return x


def integer(field: str, v: Any, *, lo: int, hi: int | None = None, what: str = "") -> int:
    given = v
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise SceneError(f"{field} = {v!r}: expected an integer{what}, got {type(v).__name__}")
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise SceneError(f"{field} = {given!r}: must be an integer {rng}{what}")
    return int(v)


def choice(field: str, v: Any, choices: Sequence[Any]) -> Any:
    if isinstance(v, bool) and not all(isinstance(c, bool) for c in choices):
        raise SceneError(f"{field} = {v!r}: must be one of {', '.join(map(repr, choices))}")
    if v not in choices:
        raise SceneError(f"{field} = {v!r}: must be one of {', '.join(map(repr, choices))}")
    return v


def boolean(field: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise SceneError(f"{field} = {v!r}: expected true or false, got {type(v).__name__}")
    return v


def number_list(field: str, v: Any, *, length: int | None, lo: float | None,
                 lo_open: bool = True, hi: float | None = None, what: str = "") -> tuple[float, ...]:
    if is_number(v):
        v = [v]
    if not isinstance(v, (list, tuple)):
        raise SceneError(f"{field} = {v!r}: expected a list of numbers{what}, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise SceneError(f"{field} = {list(v)!r}: expected {length} value(s){what}, got {len(v)}")
    if len(v) == 0:
        raise SceneError(f"{field} = []: expected at least one value{what}")
    return tuple(number(f"{field}[{k}]", x, lo=lo, hi=hi, lo_open=lo_open, hi_open=False, what=what)
                 for k, x in enumerate(v))


# TOML basic strings: escape the quote, the backslash and every control character
_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"',
                 **{chr(c): f"\\u{c:04x}" for c in (*range(0x20), 0x7F)}}


def display_name(key: Any) -> str:
    """A section or key name for a one-line message (quoted when it holds odd characters)."""
    plain = isinstance(key, str) and key.isprintable() and key and key == key.strip()
    return key if plain else repr(key)


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + "".join(_TOML_ESCAPES.get(c, c) for c in v) + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)
