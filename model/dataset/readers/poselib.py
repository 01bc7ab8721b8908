"""AMP / ASE clips (poselib `SkeletonMotion`) re-saved as `<clip>.npz` (arrays) + `<clip>.json` (names, fps).

Rotations are quaternions x, y, z, w: row 0 the root's world rotation, the others local to the parent;
`root_translation` places the root (row 0 of `local_translation` is unused). Z up: turned to Y up. Joints are
mapped by name (the AMP and ASE node orders differ). The label is the file's action: amp_humanoid_<action>,
RL_Avatar_<clip>_Motion. Files whose arrays and fps equal an earlier file's (ASE's "(0)" idles) are skipped.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ...rig.rig import quat_to_matrix
from ..sanity import clip_problem
from .clip import Z_UP_TO_Y_UP, Clip, SourceError, frame_weights, slerp, to_canonical, with_extras

_LABEL = (re.compile(r"^amp_humanoid_(?P<label>.+)$"), re.compile(r"^RL_Avatar_(?P<label>.+?)_Motion$"))
ARRAYS = ("rotation", "root_translation", "local_translation", "parent_indices")


def _label(stem: str) -> str:
    return next((m["label"] for p in _LABEL if (m := p.match(stem))), stem)


def forward_kinematics(rotation_xyzw: np.ndarray, root: np.ndarray, offsets: np.ndarray, parents) -> np.ndarray:
    """(T, J, 4) local rotations, (T, 3) root positions, (J, 3) offsets → (T, J, 3) world positions."""
    local = quat_to_matrix(rotation_xyzw[..., [3, 0, 1, 2]])
    rot = np.empty_like(local)
    pos = np.empty(local.shape[:2] + (3,))
    for j, p in enumerate(parents):
        if p < 0:
            rot[:, j], pos[:, j] = local[:, j], root
        else:
            rot[:, j] = rot[:, p] @ local[:, j]
            pos[:, j] = pos[:, p] + np.einsum("tij,j->ti", rot[:, p], offsets[j])
    return pos


def read_poselib(root: Path) -> Iterator[Clip]:
    seen: set[str] = set()
    for path in sorted(root.rglob("*.npz"), key=lambda p: ("(" in p.name, p.as_posix())):  # originals first
        meta_path = path.with_suffix(".json")
        try:
            meta = json.loads(meta_path.read_text())
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in ARRAYS}
            names, fps = list(meta["node_names"]), float(meta["fps"])
        except (OSError, KeyError, ValueError) as e:
            raise SourceError(path, f"not a readable poselib clip with its .json ({type(e).__name__}: {e})") from None
        if len(names) != arrays["rotation"].shape[1] or arrays["rotation"].shape[-1] != 4:
            raise SourceError(path, f"rotation {arrays['rotation'].shape} does not fit {len(names)} node names")
        digest = hashlib.sha256(b"".join(a.tobytes() for a in arrays.values()) + str(fps).encode()).hexdigest()
        if digest in seen:
            continue
        seen.add(digest)
        names, parents, offsets, joint_map = with_extras(
            "poselib", names, arrays["parent_indices"].tolist(), arrays["local_translation"].astype(np.float64)
        )
        rotation = arrays["rotation"].astype(np.float64)
        extra = len(names) - rotation.shape[1]  # the added end joints turn with their parents
        rotation = np.concatenate([rotation, np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(rotation), extra, 4))], 1)
        native = forward_kinematics(rotation, arrays["root_translation"].astype(np.float64), offsets, parents)
        i0, i1, w = frame_weights(np.arange(len(rotation)) / fps)  # to 20 fps: slerp, then forward kinematics
        root_path = arrays["root_translation"].astype(np.float64)
        root_path = root_path[i0] * (1 - w[:, None]) + root_path[i1] * w[:, None]
        world = forward_kinematics(slerp(rotation[i0], rotation[i1], w), root_path, offsets, parents)
        identity = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (1, len(names), 4))
        rest = forward_kinematics(identity, np.zeros((1, 3)), offsets, parents)[0]
        positions = to_canonical(names, parents, rest @ Z_UP_TO_Y_UP.T, world @ Z_UP_TO_Y_UP.T, joint_map)
        yield Clip(
            name=path.relative_to(root).as_posix(),
            positions=positions,
            label=_label(path.stem),
            problem=clip_problem(
                to_canonical(names, parents, rest @ Z_UP_TO_Y_UP.T, native @ Z_UP_TO_Y_UP.T, joint_map),
                fps,
            ),
        )
