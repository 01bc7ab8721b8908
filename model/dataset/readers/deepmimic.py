"""DeepMimic motion files (JSON {"Loop", "Frames"}) with their character file (characters/*.txt).

A frame is its duration, then per joint of the character file in order: the root's position (3) and world
rotation (4), a spherical joint's local quaternion (4, w x y z; normalised here, as DeepMimic does), a revolute
joint's angle about its local z (1), a fixed joint nothing. Frame i is at Σ duration[0..i−1]. Metres, Y up.
The label is the file's action: humanoid3d_<action>.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import numpy as np

from ...rig.rig import quat_to_matrix
from ..sanity import clip_problem
from .clip import Clip, SourceError, frame_weights, slerp, to_canonical, with_extras

VALUES = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}


@cache
def read_character(path: Path) -> tuple[list[str], list[int], np.ndarray, list[str]]:
    """Names, parents, (J, 3) offsets, joint types."""
    try:
        joints = sorted(json.loads(path.read_text())["Skeleton"]["Joints"], key=lambda j: j["ID"])
        offsets = np.array([[j["AttachX"], j["AttachY"], j["AttachZ"]] for j in joints], float)
        return [j["Name"] for j in joints], [j["Parent"] for j in joints], offsets, [j["Type"] for j in joints]
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise SourceError(path, f"not a DeepMimic character file ({type(e).__name__}: {e})") from None


def _revolute(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def world_positions(frames: np.ndarray, parents: list[int], offsets: np.ndarray, types: list[str]) -> np.ndarray:
    """(T, 1 + values) frames → (T, J, 3) world joint positions."""
    T = len(frames)
    rot = np.empty((T, len(parents), 3, 3))
    pos = np.empty((T, len(parents), 3))
    column = 1
    for j, (p, kind) in enumerate(zip(parents, types, strict=True)):
        if kind == "none":
            pos[:, j], local = frames[:, column : column + 3], quat_to_matrix(frames[:, column + 3 : column + 7])
        elif kind == "spherical":
            local = quat_to_matrix(frames[:, column : column + 4])
        elif kind == "revolute":
            local = _revolute(frames[:, column])
        else:
            local = np.broadcast_to(np.eye(3), (T, 3, 3))
        column += VALUES[kind]
        if p < 0:
            rot[:, j] = local
        else:
            rot[:, j] = rot[:, p] @ local
            pos[:, j] = pos[:, p] + np.einsum("tij,j->ti", rot[:, p], offsets[j])
    return pos


def at_fps_frames(frames: np.ndarray, times: np.ndarray, types: list[str]) -> np.ndarray:
    """Frames onto the 20 fps grid: quaternions slerped, positions and angles interpolated linearly."""
    i0, i1, w = frame_weights(times)
    out = frames[i0] * (1 - w[:, None]) + frames[i1] * w[:, None]
    column = 1
    for kind in types:
        quat = {"none": slice(column + 3, column + 7), "spherical": slice(column, column + 4)}.get(kind)
        if quat is not None:
            out[:, quat] = slerp(frames[i0, quat], frames[i1, quat], w)
        column += VALUES[kind]
    return out


def _rest_frame(types: list[str]) -> np.ndarray:
    """(1, 1 + values): every joint at its identity rotation, the root at the origin."""
    values = {"none": [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "spherical": [1.0, 0.0, 0.0, 0.0], "revolute": [0.0]}
    return np.array([[0.0] + [v for t in types for v in values.get(t, [])]])


def read_deepmimic(root: Path, character: str = "characters/humanoid3d.txt") -> Iterator[Clip]:
    names, parents, offsets, types = read_character(root / character)
    names, parents, offsets, joint_map = with_extras("deepmimic", names, parents, offsets)
    types = types + ["fixed"] * (len(names) - len(types))  # the added end joints carry no values
    width = 1 + sum(VALUES[t] for t in types)
    for path in sorted((root / "motions").glob("*.txt")):
        try:
            frames = np.array(json.loads(path.read_text())["Frames"], dtype=np.float64)
        except (OSError, KeyError, ValueError) as e:
            raise SourceError(path, f"not a DeepMimic motion file ({type(e).__name__}: {e})") from None
        if frames.ndim != 2 or frames.shape[1] != width or len(frames) < 2:
            raise SourceError(path, f"frames of shape {frames.shape}; the character needs {width} numbers each")
        times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
        world = world_positions(at_fps_frames(frames, times, types), parents, offsets, types)
        rest = world_positions(_rest_frame(types), parents, offsets, types)[0]
        native = world_positions(frames, parents, offsets, types)
        yield Clip(
            name=path.relative_to(root).as_posix(),
            positions=to_canonical(names, parents, rest, world, joint_map),
            label=path.stem.removeprefix("humanoid3d_"),
            problem=clip_problem(to_canonical(names, parents, rest, native, joint_map), 1 / np.median(np.diff(times))),
        )
