"""Configs are files: YAML sections become dataclasses, and a misspelt key is an error, not a silent default.
A file may start from another with `base: <path relative to it>` and override single keys of its sections."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


def dataclass_from_dict(cls: type[T], data: dict[str, Any], what: str) -> T:
    """`cls(**data)`, refusing keys `cls` does not have with a message naming them and the config kind."""
    unknown = sorted(set(data) - {f.name for f in fields(cls)})  # type: ignore[arg-type]
    if unknown:
        raise ValueError(f"unknown {what} config field(s): {', '.join(unknown)}")
    return cls(**data)


def read_config(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A YAML config as a dict, with its `base:` chain merged in (sections merge key by key; the file wins)."""
    path = Path(path).resolve()
    if path in _seen:
        raise ValueError(f"config {path}: `base:` loops back to itself")
    data = yaml.safe_load(path.read_text()) or {}
    base = data.pop("base", None)
    if base is None:
        return data
    merged = read_config(path.parent / base, (*_seen, path))
    for key, value in data.items():
        both_sections = isinstance(value, dict) and isinstance(merged.get(key), dict)
        merged[key] = {**merged[key], **value} if both_sections else value
    return merged
