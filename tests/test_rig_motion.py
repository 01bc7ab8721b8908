"""A generated motion on the user's own joints (model/rig/animate.py) and the files written onto their rig.

Rigs are made as in tests/test_rig.py (the exporter's canonical rig rewritten into other families), here with
bone rolls: every joint node gets a random rest rotation, its children's translations turned to match, so the
rest positions stay and only the rest frames change. The motion is a canonical rig posed by random smooth
rotations on the rig's measured skeleton (rigid, as MRO's output is), so the canonical fit is exact and what is
measured is the rig's own.
"""

import numpy as np
import pytest
import torch

from omniskel.model.export import MotionClip
from omniskel.model.export.rig import build_rig
from omniskel.model.kinematics import forward_kinematics
from omniskel.model.rig import inspect_rig
from omniskel.model.rig.animate import animate_rig
from omniskel.model.rig.mapping import canonical_positions
from omniskel.model.skeleton import presets

from .test_rig import MIXAMO, UE5, Gltf, a_pose, fingers_and_ends

pytestmark = pytest.mark.timeout(60)
FIT_MM = 1.0


def _quat(axis_angle: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(axis_angle, axis=-1, keepdims=True)
    axis = axis_angle / np.maximum(angle, 1e-12)
    return np.concatenate((np.cos(angle / 2), np.sin(angle / 2) * axis), axis=-1)


def _matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def with_rolls(rig: Gltf, seed: int = 0) -> Gltf:
    """Every joint node turned by a random rest rotation; its children's translations follow, so no joint moves."""
    rng = np.random.default_rng(seed)
    nodes = rig.doc["nodes"]
    joints = set(rig.doc["skins"][0]["joints"])
    world = {}  # node → (rotation, position), translation-only nodes as the exporter writes them

    def walk(n: int, rotation: np.ndarray, position: np.ndarray) -> None:
        position = position + rotation @ np.array(nodes[n].get("translation", [0.0, 0.0, 0.0]))
        world[n] = (rotation, position)
        for c in nodes[n].get("children", []):
            walk(c, rotation, position)

    walk(rig.doc["scenes"][0]["nodes"][0], np.eye(3), np.zeros(3))
    turned = {n: _matrix(_quat(rng.normal(size=3))) if n in joints else np.eye(3) for n in world}
    for n, (_, position) in world.items():
        node = nodes[n]
        parent = next((p for p in world if n in nodes[p].get("children", [])), None)
        parent_rot = turned[parent] if parent is not None else np.eye(3)
        parent_pos = world[parent][1] if parent is not None else np.zeros(3)
        node["translation"] = (parent_rot.T @ (position - parent_pos)).tolist()
        local = parent_rot.T @ turned[n]
        q = _quat_of(local)
        node["rotation"] = [q[1], q[2], q[3], q[0]]
    return rig


def _quat_of(m: np.ndarray) -> np.ndarray:
    from omniskel.model.rig.rig import matrix_to_trs

    full = np.eye(4)
    full[:3, :3] = m
    return matrix_to_trs(full)[1]


def moving(skeleton, frames: int = 40, seed: int = 1) -> np.ndarray:
    """(T, 22, 3) a rigid canonical motion on `skeleton`: smooth random rotations up to ~50°, walking forward."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)[:, None, None]
    axis_angle = rng.normal(size=(1, 22, 3)) * 0.5 * np.sin(2 * np.pi * t + rng.uniform(0, 6, (1, 22, 1)))
    root = np.stack((0.1 * np.sin(3 * t[:, 0, 0]), 0.9 + 0.02 * t[:, 0, 0], 1.5 * t[:, 0, 0]), axis=-1)
    positions = forward_kinematics(
        torch.from_numpy(_quat(axis_angle)), torch.from_numpy(skeleton.offsets), torch.from_numpy(root)
    )
    return positions.numpy()


def mixamo_a_pose() -> Gltf:
    names = {c: "mixamorig:" + m for c, m in MIXAMO.items()}
    return with_rolls(fingers_and_ends(Gltf(a_pose(45.0)).rename(names), names, "mixamorig:{side}HandIndex{k}"))


def ue5_five_spine() -> Gltf:
    rig = Gltf(a_pose(30.0)).rename(UE5).insert_above("spine_03", "spine_02").insert_above("spine_05", "spine_04")
    rig.insert_above("head", "neck_02").insert_above("lowerarm_l", "upperarm_twist_01_l", 0.5)
    return with_rolls(rig, seed=5)


def z_up_centimetres() -> Gltf:
    """Blender-style: the skin's joints in Z-up centimetres under an Armature node that turns and scales them."""
    rig = Gltf(presets()["stocky"]).rename(MIXAMO)
    for node in rig.doc["nodes"][:22]:
        x, y, z = node["translation"]
        node["translation"] = [100 * x, -100 * z, 100 * y]
    rig = with_rolls(rig, seed=7).add_root("Armature")
    armature = rig.doc["nodes"][rig.node("Armature")]
    armature["rotation"], armature["scale"] = [-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)], [0.01] * 3
    rig.doc["skins"][0]["joints"].remove(rig.node("Armature"))
    return rig


RIGS = {"mixamo A-pose, fingers, twist": mixamo_a_pose, "ue5 five spine": ue5_five_spine,
        "z-up centimetres": z_up_centimetres}  # fmt: skip


def solved(make):
    report = inspect_rig(make().bytes(), "gltf")
    clip = MotionClip(positions=moving(report.skeleton), skeleton=report.skeleton)
    return report, clip, animate_rig(report, build_rig(clip))


def on_canonical_frame(report, file_positions: np.ndarray) -> np.ndarray:
    """(F, J, 3) world positions in file units → the canonical joints (F, 22, 3) in the generated motion's frame."""
    rig = report.rig
    metres = file_positions * rig.metres_per_unit
    if rig.up_axis == "Z":
        metres = metres[..., [0, 2, 1]] * [1.0, 1.0, -1.0]
    metres[..., 1] -= rig.rest_positions_m()[:, 1].min()
    return canonical_positions(report.mapping.joints, rig.names, metres @ report.turn.T)


def bone_lengths(rig, positions: np.ndarray) -> np.ndarray:
    """(F, J − 1) parent → joint distances."""
    return np.stack([np.linalg.norm(positions[:, j] - positions[:, p], axis=-1)
                     for j, p in enumerate(rig.parents) if p >= 0], axis=1)  # fmt: skip


@pytest.mark.parametrize("name", list(RIGS))
def test_mapped_joints_follow_the_motion_and_bones_keep_their_lengths(name):
    report, clip, motion = solved(RIGS[name])
    rig = report.rig
    # An independent FK of the written local rotations with the rig's own rest translations and scales.
    world = np.empty((motion.frames, len(rig.names), 4, 4))
    for j, p in enumerate(rig.parents):
        local = np.zeros((motion.frames, 4, 4))
        local[:, :3, :3] = np.stack([_matrix(q) for q in motion.rotations[:, j]]) * rig.scales[j]
        local[:, :3, 3] = motion.pelvis_translation if j == motion.pelvis else rig.offsets[j]
        local[:, 3, 3] = 1.0
        world[:, j] = (rig.root_parent if p < 0 else world[:, p]) @ local
    positions = world[:, :, :3, 3]
    np.testing.assert_allclose(positions, motion.positions, atol=1e-9 / rig.metres_per_unit)
    error_mm = np.linalg.norm(on_canonical_frame(report, positions) - clip.positions, axis=-1) * 1000
    assert error_mm.max() <= FIT_MM and motion.fit_error_mm[0] == pytest.approx(error_mm.max(), abs=1e-6)
    rest = rig.rest_matrices()[None, :, :3, 3]
    np.testing.assert_allclose(bone_lengths(rig, positions), bone_lengths(rig, rest).repeat(motion.frames, 0),
                               rtol=1e-9)  # fmt: skip
    held = [j for j in range(len(rig.names)) if j not in motion.moving]
    np.testing.assert_allclose(np.abs((motion.rotations[:, held] * rig.rotations[held]).sum(-1)), 1.0, atol=1e-9)
