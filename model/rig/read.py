"""A rig file's bytes → a `UserRig`: the format from the file name (or given), the size checked before parsing."""

from __future__ import annotations

from pathlib import Path

from .bvh import read_bvh_rig
from .gltf import read_gltf_rig
from .rig import MAX_FILE_BYTES, UserRig, fail
from .usd import read_usd_rig

RIG_FORMATS = ("bvh", "gltf", "glb", "usda", "usdc", "usdz")
EXTENSIONS = {".bvh": "bvh", ".gltf": "gltf", ".glb": "glb", ".vrm": "glb", ".usda": "usda", ".usdc": "usdc",
              ".usdz": "usdz", ".usd": "usd"}  # fmt: skip


def format_of(filename: str | Path, data: bytes) -> str:
    """The rig format of a file name; a .usd file is text or crate, told by its first bytes."""
    fmt = EXTENSIONS.get(Path(filename).suffix.lower())
    if fmt is None:
        raise fail(["format"], f"unknown rig file extension {Path(filename).suffix!r}; use {', '.join(EXTENSIONS)}")
    if fmt == "usd":
        fmt = "usdc" if data[:8] == b"PXR-USDC" else "usda"
    return fmt


def read_rig(data: bytes, fmt: str) -> UserRig:
    """Parse a rig file of format `fmt` (one of RIG_FORMATS). Raises RigFileError naming where it failed."""
    if fmt not in RIG_FORMATS:
        raise fail(["format"], f"unknown rig format {fmt!r}; supported: {', '.join(RIG_FORMATS)}")
    if len(data) > MAX_FILE_BYTES:
        raise fail(["size"], f"{len(data)} bytes; at most {MAX_FILE_BYTES} are accepted")
    if fmt == "bvh":
        return read_bvh_rig(data)
    if fmt in ("gltf", "glb"):
        return read_gltf_rig(data, fmt)
    return read_usd_rig(data, fmt)


def read_rig_file(path: str | Path) -> tuple[UserRig, bytes]:
    """A rig file from disk and its bytes (the rig id is their hash)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise fail(["size"], f"{size} bytes; at most {MAX_FILE_BYTES} are accepted")
        data = path.read_bytes()
    except OSError as exc:
        raise fail(["file"], f"cannot read {path}: {exc.strerror}") from None
    return read_rig(data, format_of(path, data)), data
