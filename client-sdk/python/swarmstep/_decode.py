"""Checked conversion of decoded JSON into typed values, for the generated models.

Every converter takes the value and where it sits (``SessionInfo.brains.r1.replies``) and either
returns the value with its Python type or raises :class:`~swarmstep.errors.DecodeError` naming
that place: an answer that does not match the server's schema fails loudly, never silently.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from .errors import DecodeError

T = TypeVar("T")
Conv = Callable[[Any, str], T]


def obj(value: Any, where: str) -> dict[str, Any]:
    """A JSON object."""
    if not isinstance(value, dict):
        raise DecodeError(where, f"expected an object, got {_show(value)}")
    return value


def req(d: Mapping[str, Any], key: str, conv: Conv[T], where: str) -> T:
    """A required field."""
    if key not in d:
        raise DecodeError(f"{where}.{key}", "missing")
    return conv(d[key], f"{where}.{key}")


def opt(d: Mapping[str, Any], key: str, conv: Conv[T], where: str) -> T | None:
    """An optional field: ``None`` when absent or null."""
    value = d.get(key)
    if value is None:
        return None
    return conv(value, f"{where}.{key}")


def as_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DecodeError(where, f"expected an integer, got {_show(value)}")
    return value


def as_float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DecodeError(where, f"expected a number, got {_show(value)}")
    return float(value)


def as_str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise DecodeError(where, f"expected a string, got {_show(value)}")
    return value


def as_bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise DecodeError(where, f"expected true or false, got {_show(value)}")
    return value


def as_any(value: Any, where: str) -> Any:
    return value


def as_json_object(value: Any, where: str) -> dict[str, Any]:
    return obj(value, where)


def as_list(conv: Conv[T]) -> Conv[list[T]]:
    def convert(value: Any, where: str) -> list[T]:
        if not isinstance(value, list):
            raise DecodeError(where, f"expected an array, got {_show(value)}")
        return [conv(item, f"{where}[{i}]") for i, item in enumerate(value)]

    return convert


def as_map(conv: Conv[T]) -> Conv[dict[str, T]]:
    def convert(value: Any, where: str) -> dict[str, T]:
        return {k: conv(v, f"{where}.{k}") for k, v in obj(value, where).items()}

    return convert


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
