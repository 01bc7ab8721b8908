"""What every reader returns, and the steps they share: a rig's joints → the canonical 22; frames → 20 fps
(rotations slerped before forward kinematics where a reader has them, so fast bones keep their length)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ...rig import canonical_positions, map_rig

HUMANOID_EXTRAS = Path(__file__).with_name("humanoid_extras.json")
FPS = 20  # every clip leaves its reader at HumanML3D's rate
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) → (x, z, −y)


class SourceError(ValueError):
    """A source file that cannot be read; the message is one line naming the file."""

    def __init__(self, path: str | Path, problem: str):
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class Clip:
    name: str  # unique in its source: the file's path below the source folder (+ "#start-end" for a segment)
    positions: np.ndarray  # (T, 22, 3) canonical joints, metres, Y up, FPS
    label: str  # action label from file or folder names; "" where the source has sentences only
    captions: tuple[str, ...] = ()  # the source's own sentences (none: captions come from the label)
    split: str | None = None  # the source's own split, where it has one
    style: str | None = None  # Bandai's style label (its captions say it)
    problem: str | None = None  # what sanity.clip_problem found, at the source's own frame rate


@cache
def humanoid_extras(reader: str) -> dict:
    """The end points a reader adds to the 15-joint physics humanoid, and how they map (humanoid_extras.json)."""
    return json.loads(HUMANOID_EXTRAS.read_text())[reader]


def with_extras(reader: str, names: list[str], parents: list[int], offsets: np.ndarray):
    """The rig (renamed where the reader's entry says) plus the reader's extra end joints whose parents it has:
    names, parents, (J', 3) offsets, joint_map."""
    names = [humanoid_extras(reader)["names"].get(n, n) for n in names]
    extras = {n: e for n, e in humanoid_extras(reader)["joints"].items() if e["parent"] in names}
    if not extras:
        return names, parents, offsets, {}
    joint_map = {c: j for c, j in humanoid_extras(reader)["joint_map"].items() if j in extras or j in names}
    return (
        [*names, *extras],
        [*parents, *(names.index(e["parent"]) for e in extras.values())],
        np.concatenate([offsets, [e["offset"] for e in extras.values()]]),
        joint_map,
    )


@cache
def _mapping(names: tuple[str, ...], parents: tuple[int, ...], rest: bytes, joint_map: str) -> dict:
    return map_rig(names, parents, np.frombuffer(rest).reshape(-1, 3), joint_map=json.loads(joint_map)).joints


def mapping_of(names: list[str], parents: list[int], rest: np.ndarray, joint_map: dict | None = None) -> dict:
    """The entries `map_rig` chooses from the names and the (J, 3) rest pose (metres, Y up), `joint_map`
    ({canonical: joint}) overriding; one mapping per distinct rig."""
    key = (tuple(names), tuple(int(p) for p in parents), np.asarray(rest, np.float64).tobytes())
    return _mapping(*key, json.dumps(joint_map or {}, sort_keys=True))


def to_canonical(
    names: list[str], parents: list[int], rest: np.ndarray, world: np.ndarray, joint_map: dict | None = None
) -> np.ndarray:
    """(T, J, 3) rig joint positions → (T, 22, 3) canonical ones (`mapping_of`)."""
    return canonical_positions(mapping_of(names, parents, rest, joint_map), names, world)


def frame_weights(times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each frame of the FPS grid from times[0] to times[-1]: the source frames before and after it and the
    weight of the later one."""
    grid = np.arange(int(np.floor((times[-1] - times[0]) * FPS + 1e-6)) + 1) / FPS + times[0]
    i1 = np.clip(np.searchsorted(times, grid + 1e-9, side="right"), 1, len(times) - 1)
    w = np.clip((grid - times[i1 - 1]) / (times[i1] - times[i1 - 1]), 0.0, 1.0)
    return i1 - 1, i1, w


def at_fps(positions: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(T, J, 3) positions at `times` (seconds, increasing) → the FPS grid, linearly interpolated."""
    i0, i1, w = frame_weights(times)
    return positions[i0] * (1 - w[:, None, None]) + positions[i1] * w[:, None, None]


def slerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(T, ..., 4) unit quaternions a → b (any component order), w (T,): the shorter arc."""
    w = w.reshape((-1,) + (1,) * (a.ndim - 1))
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    angle = np.arccos(dot)
    small = angle < 1e-6
    sin = np.where(small, 1.0, np.sin(angle))
    wa = np.where(small, 1 - w, np.sin((1 - w) * angle) / sin)
    wb = np.where(small, w, np.sin(w * angle) / sin)
    return wa * a + wb * b
