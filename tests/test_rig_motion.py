"""A generated motion on the user's own joints (model/rig/animate.py) and the files written onto their rig.

Rigs are made as in tests/test_rig.py (the exporter's canonical rig rewritten into other families), here with
bone rolls: every joint node gets a random rest rotation, its children's translations turned to match, so the
rest positions stay and only the rest frames change. The motion is a canonical rig posed by random smooth
rotations on the rig's measured skeleton (rigid, as MRO's output is), so the canonical fit is exact and what is
measured is the rig's own.
"""

import base64
import json
import re
import struct
import warnings

import numpy as np
import pytest
import torch

from omniskel.model.export import MotionClip
from omniskel.model.export.rig import build_rig
from omniskel.model.kinematics import forward_kinematics
from omniskel.model.rig import inspect_rig
from omniskel.model.rig.animate import animate_rig
from omniskel.model.rig.mapping import canonical_positions
from omniskel.model.rig.write import write_on_rig
from omniskel.model.skeleton import presets

from .test_export_formats import run_validator
from .test_rig import CC, MIXAMO, UE5, Gltf, a_pose, exported, fingers_and_ends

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


def character_creator_root_above_the_pelvis() -> Gltf:
    """CC_Base_BoneRoot above the pelvis (it holds still), a zero-length CC_Base_Pelvis above both thighs."""
    rig = Gltf(presets()["stocky"]).rename(CC).add_root("CC_Base_BoneRoot")
    rig.insert_above("CC_Base_Head", "CC_Base_NeckTwist02").insert_above("CC_Base_L_Thigh", "CC_Base_Pelvis", 0.0)
    return with_rolls(rig, seed=9)


RIGS = {"mixamo A-pose, fingers, twist": mixamo_a_pose, "ue5 five spine": ue5_five_spine,
        "z-up centimetres": z_up_centimetres, "cc root above the pelvis": character_creator_root_above_the_pelvis}  # fmt: skip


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


def bone_lengths(report, positions: np.ndarray) -> np.ndarray:
    """(F, bones) parent → joint distances; the pelvis's translation is the root motion, so it is no bone."""
    rig = report.rig
    pelvis = rig.names.index(report.mapping.joints["pelvis"])
    return np.stack([np.linalg.norm(positions[:, j] - positions[:, p], axis=-1)
                     for j, p in enumerate(rig.parents) if p >= 0 and j != pelvis], axis=1)  # fmt: skip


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
    np.testing.assert_allclose(bone_lengths(report, positions), bone_lengths(report, rest).repeat(motion.frames, 0),
                               rtol=1e-9)  # fmt: skip
    held = [j for j in range(len(rig.names)) if j not in motion.moving]
    np.testing.assert_allclose(np.abs((motion.rotations[:, held] * rig.rotations[held]).sum(-1)), 1.0, atol=1e-9)


def assert_lengths_kept(report, positions: np.ndarray) -> None:
    """Every frame's bone lengths are the rig's rest ones, to what a file's float32 or 6 decimals hold (2 µm)."""
    rig = report.rig
    rest = bone_lengths(report, rig.rest_matrices()[None, :, :3, 3])
    assert np.abs(bone_lengths(report, positions) - rest).max() * rig.metres_per_unit < 2e-6


def rebound(rig: Gltf) -> bytes:
    """The rig file with inverse bind matrices for every skin joint (the ones added by the helpers included), as
    a valid skinned glTF has them: the inverse of each joint's rest world matrix."""
    from omniskel.model.rig import read_rig

    user = read_rig(rig.bytes(), "gltf")
    world = dict(zip(user.nodes, user.rest_matrices(), strict=True))
    skin = rig.doc["skins"][0]
    ibm = np.stack([np.linalg.inv(world[n]) for n in skin["joints"]]).transpose(0, 2, 1).astype(np.float32)
    doc = rig.doc
    doc["buffers"].append(
        {
            "byteLength": ibm.nbytes,
            "uri": "data:application/octet-stream;base64," + base64.b64encode(ibm.tobytes()).decode(),
        }
    )
    doc["bufferViews"].append({"buffer": len(doc["buffers"]) - 1, "byteLength": ibm.nbytes})
    doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5126,
                             "count": len(skin["joints"]), "type": "MAT4"})  # fmt: skip
    skin["inverseBindMatrices"] = len(doc["accessors"]) - 1
    skin.pop("skeleton", None)  # optional, and a root added above it would make it wrong
    for node in doc["nodes"]:  # the helpers' new leaves have "children": [], which glTF forbids
        if node.get("children") == []:
            del node["children"]
    return json.dumps(doc).encode()


def bvh_z_up_centimetres() -> bytes:
    """The exporter's BVH (centimetres) renamed to Mixamo's names and turned Z up."""
    text = exported(a_pose(40.0), "bvh").decode()
    for canonical, mixamo in MIXAMO.items():
        text = re.sub(rf"\b(ROOT|JOINT) {canonical}\b", rf"\1 mixamorig:{mixamo}", text)

    def z_up(match):  # (x, y, z) Y up → (x, −z, y) Z up
        x, y, z = (float(v) for v in match.group(1).split())
        return f"OFFSET {x:.6f} {-z:.6f} {y:.6f}"

    return re.sub(r"OFFSET ([-\d. ]+)", z_up, text).encode()


def _written(name: str, fmt: str, fps: int = 20):
    data, kind = (bvh_z_up_centimetres(), "bvh") if name == BVH_RIG else (rebound(RIGS[name]()), "gltf")
    report = inspect_rig(data, kind)
    clip = MotionClip(positions=moving(report.skeleton), skeleton=report.skeleton)
    motion = animate_rig(report, build_rig(clip, fps))
    return report, clip, motion, write_on_rig(motion, data, fmt)


BVH_RIG = "bvh in, mixamo, z-up centimetres"


@pytest.mark.parametrize("name", [*RIGS, BVH_RIG])
def test_bvh_on_the_users_joints_read_back_with_bvhio(name, tmp_path):
    with warnings.catch_warnings():  # bvhio imports pyglm under its deprecated name
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio
    report, clip, motion, data = _written(name, "bvh")
    rig = report.rig
    if name == BVH_RIG:
        assert (rig.up_axis, rig.units) == ("Z", "cm") and report.rest_pose["kind"] == "A-pose"
    path = tmp_path / "motion.bvh"
    path.write_bytes(data)
    root = bvhio.readAsHierarchy(str(path))
    joints = {joint.Name: joint for joint, _, _ in root.layout()}
    assert set(joints) == set(rig.names) and len(joints) == len(rig.names)
    order = [joints[n] for n in rig.names]
    for joint, p in zip(order, rig.parents, strict=True):
        assert joint.Parent is (order[p] if p >= 0 else None)
    positions = np.empty((motion.frames, len(rig.names), 3))
    for f in range(motion.frames):
        root.loadPose(f)
        positions[f] = [list(j.PositionWorld) for j in order]
    # the BVH is in the file's world frame: the transform above the root (here a Z-up cm armature) is baked in
    error_mm = np.linalg.norm(on_canonical_frame(report, positions) - clip.positions, axis=-1) * 1000
    assert error_mm.max() <= FIT_MM, error_mm.max()
    assert_lengths_kept(report, positions)


def _gltf_file(data: bytes) -> tuple[dict, bytes]:
    if data[:4] == b"glTF":
        length = struct.unpack_from("<I", data, 12)[0]
        return json.loads(data[20 : 20 + length]), data[28 + length :]
    doc = json.loads(data)
    return doc, base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])


def _accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = doc["bufferViews"][acc["bufferView"]].get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(blob, np.float32, acc["count"] * width, start).reshape(-1, width).astype(np.float64)


def gltf_node_world(doc: dict, blob: bytes, animation: int) -> np.ndarray:
    """(F, nodes, 4, 4) world matrices of every node, animated by `animation` at its keys (TRS with scale)."""
    nodes, anim = doc["nodes"], doc["animations"][animation]
    frames = len(_accessor(doc, blob, anim["samplers"][0]["input"]))
    trs = {k: [np.tile(n.get(k, d), (frames, 1)).astype(float) for n in nodes]
           for k, d in (("translation", [0, 0, 0]), ("rotation", [0, 0, 0, 1]), ("scale", [1, 1, 1]))}  # fmt: skip
    for channel in anim["channels"]:
        trs[channel["target"]["path"]][channel["target"]["node"]] = _accessor(
            doc, blob, anim["samplers"][channel["sampler"]]["output"]
        )
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world = {}

    def solve(i: int) -> np.ndarray:
        if i not in world:
            x, y, z, w = trs["rotation"][i].T
            local = np.zeros((frames, 4, 4))
            local[:, :3, :3] = np.stack([_matrix(q) for q in np.stack((w, x, y, z), -1)]) * trs["scale"][i][:, None]
            local[:, :3, 3], local[:, 3, 3] = trs["translation"][i], 1.0
            world[i] = solve(parent[i]) @ local if i in parent else local
        return world[i]

    return np.stack([solve(i) for i in range(len(nodes))], axis=1)


@pytest.mark.parametrize("name", list(RIGS))
def test_gltf_and_glb_are_the_users_file_with_one_animation_more(name, tmp_path):
    files = {}
    for fmt in ("glb", "gltf"):
        report, clip, _, data = _written(name, fmt)
        files[tmp_path / f"motion.{fmt}"] = data
        (tmp_path / f"motion.{fmt}").write_bytes(data)
    (tmp_path / "rig.gltf").write_bytes(rebound(RIGS[name]()))
    for path, issues in zip([tmp_path / "rig.gltf", *files], run_validator([tmp_path / "rig.gltf", *files])):
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (path.name, issues["messages"])
    source = json.loads(rebound(RIGS[name]()))
    rig = report.rig
    for data in files.values():
        doc, blob = _gltf_file(data)
        assert [n["name"] for n in doc["nodes"]] == [n["name"] for n in source["nodes"]]
        assert doc["skins"][0]["joints"] == source["skins"][0]["joints"] and doc["meshes"] == source["meshes"]
        assert doc["animations"][1:] == source["animations"] and doc["animations"][0]["name"] == "omniskel"
        world = gltf_node_world(doc, blob, 0)[..., :3, 3][:, list(rig.nodes)]  # (F, J, 3) the skin's joints
        error_mm = np.linalg.norm(on_canonical_frame(report, world) - clip.positions, axis=-1) * 1000
        assert error_mm.max() <= FIT_MM, error_mm.max()
        assert_lengths_kept(report, world)


def usd_z_up_centimetres_with_rolls() -> bytes:
    """The exporter's USD (with its bone mesh) in Z-up centimetres, every joint's rest frame turned at random."""
    from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.ImportFromString(exported(a_pose(35.0), "usda").decode())
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    parents = list(UsdSkel.Topology(skel.GetJointsAttr().Get()).GetParentIndices())
    local = np.array(skel.GetRestTransformsAttr().Get())[:, 3, :3][:, [0, 2, 1]] * [100.0, -100.0, 100.0]
    world = np.array([local[j] for j in range(len(parents))])
    for j, p in enumerate(parents):
        world[j] = local[j] + (world[p] if p >= 0 else 0.0)
    rng = np.random.default_rng(3)
    turned = [_matrix(_quat(rng.normal(size=3))) for _ in parents]
    rest, bind = np.tile(np.eye(4), (len(parents), 1, 1)), np.tile(np.eye(4), (len(parents), 1, 1))
    for j, p in enumerate(parents):  # column-vector matrices, stored transposed (Gf's row vectors)
        parent_rot, parent_pos = (turned[p], world[p]) if p >= 0 else (np.eye(3), np.zeros(3))
        rest[j, :3, :3], rest[j, :3, 3] = parent_rot.T @ turned[j], parent_rot.T @ (world[j] - parent_pos)
        bind[j, :3, :3], bind[j, :3, 3] = turned[j], world[j]
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(rest.transpose(0, 2, 1).copy()))
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(bind.transpose(0, 2, 1).copy()))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Character/Bones"))
    points = np.array(mesh.GetPointsAttr().Get())[:, [0, 2, 1]] * [100.0, -100.0, 100.0]
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy((np.array(mesh.GetNormalsAttr().Get())[:, [0, 2, 1]]
                                                       * [1.0, -1.0, 1.0]).astype(np.float32)))  # fmt: skip
    mesh.GetExtentAttr().Set(Vt.Vec3fArray.FromNumpy(np.stack((points.min(0), points.max(0))).astype(np.float32)))
    return layer.ExportToString().encode()


@pytest.mark.parametrize("fmt", ["usda", "usdc"])
def test_usd_is_the_users_stage_with_one_skel_animation_more(fmt, tmp_path):
    from pxr import Usd, UsdGeom, UsdSkel, UsdValidation

    data = usd_z_up_centimetres_with_rolls()
    report = inspect_rig(data, "usda")
    rig = report.rig
    assert (rig.up_axis, rig.units, report.rest_pose["kind"]) == ("Z", "cm", "A-pose")
    clip = MotionClip(positions=moving(report.skeleton), skeleton=report.skeleton)
    motion = animate_rig(report, build_rig(clip, 20))
    path = tmp_path / f"motion.{fmt}"
    path.write_bytes(write_on_rig(motion, data, fmt))
    stage = Usd.Stage.Open(str(path))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    assert [e.GetMessage() for e in errors if not e.HasNoError()] == []
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetTimeCodesPerSecond() == 20 and stage.GetEndTimeCode() == motion.frames - 1
    assert stage.GetPrimAtPath("/Character/Bones").IsA(UsdGeom.Mesh)  # the user's mesh is still there
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(rig.skeleton_path))
    assert list(skel.GetJointNamesAttr().Get()) == list(rig.names)
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetDefaultPrim()), Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(skel)
    assert query.GetAnimQuery().GetPrim().GetName() == "omniskel"
    world = np.empty((motion.frames, len(rig.names), 3))
    for f in range(motion.frames):
        xforms = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(f)))
        world[f] = [np.array(m.ExtractTranslation()) for m in xforms]
    error_mm = np.linalg.norm(on_canonical_frame(report, world) - clip.positions, axis=-1) * 1000
    assert error_mm.max() <= FIT_MM, error_mm.max()
    assert_lengths_kept(report, world)


def test_glb_at_30_fps_keys_every_output_frame_of_the_resampled_rig():
    report, clip, motion, data = _written("ue5 five spine", "glb", fps=30)
    doc, blob = _gltf_file(data)
    animation = doc["animations"][0]
    times = _accessor(doc, blob, animation["samplers"][0]["input"])[:, 0]
    assert motion.frames == round(len(clip.positions) / 20 * 30) and animation["extras"]["fps"] == 30
    np.testing.assert_allclose(times, np.arange(motion.frames) / 30, atol=1e-6)
    world = gltf_node_world(doc, blob, 0)[..., :3, 3][:, list(report.rig.nodes)]
    assert np.abs(world - motion.positions).max() < 1e-5  # the file is the solve, at every output frame
    assert_lengths_kept(report, world)
