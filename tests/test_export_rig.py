"""The rig every format carries (solve, resample, fit error) and the registry's contract and errors."""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pytest
import torch

from omniskel.bench.export import procedural_motion
from omniskel.model.bvh import _axis_rotation
from omniskel.model.export import OUTPUT_FPS, ExportError, MotionClip, export, formats, get_format, write
from omniskel.model.export.bvh import euler_zxy_degrees
from omniskel.model.export.fixed import format_fixed, nested_json
from omniskel.model.export.rig import build_rig, build_rigs, frame_count, proxy_mesh, solve_rig_batch
from omniskel.model.kinematics import matrix_to_quat
from omniskel.model.skeleton import presets
from tests.fake_cuda import fake_cuda


@pytest.fixture(scope="module")
def rigid_clip() -> MotionClip:
    """A motion that is exactly FK of some rotations on the skeleton, so a perfect rig exists."""
    skeleton = presets()["tall_adult"]
    return MotionClip(procedural_motion(skeleton, frames=41), skeleton, seed=3, model="m")


def test_rigid_motion_is_reproduced(rigid_clip):
    rig = build_rig(rigid_clip)
    assert rig.frames == 41 and rig.fps == 20
    np.testing.assert_allclose(rig.positions, rigid_clip.positions, atol=1e-5)  # float32 input
    assert rig.fit_error_mm[0] < 0.01
    np.testing.assert_allclose(np.linalg.norm(rig.rotations, axis=-1), 1.0, atol=1e-9)


def test_fit_error_reports_sibling_disagreement(rigid_clip):
    """Moving the hips apart (pelvis has three children) cannot be followed by a rigid rig."""
    positions = rigid_clip.positions.copy()
    positions[:, 1] += np.array([0.02, 0.0, 0.0], dtype=np.float32)  # left hip 2 cm outward
    rig = build_rig(MotionClip(positions, rigid_clip.skeleton))
    assert rig.fit_error_mm[1] > 1.0 and rig.fit_error_mm[0] < 40.0
    # bone lengths of the rig stay the skeleton's, whatever the positions do
    np.testing.assert_allclose(
        np.linalg.norm(np.diff(rig.positions[:, [0, 1]], axis=1), axis=-1), rig.bone_lengths[1], rtol=1e-9
    )


@pytest.mark.parametrize("fps", OUTPUT_FPS)
@pytest.mark.parametrize("native", [1, 7, 41])
def test_frame_counts_and_resampling(rigid_clip, fps, native):
    clip = MotionClip(rigid_clip.positions[:native], rigid_clip.skeleton)
    rig = build_rig(clip, fps)
    # round(duration_s × fps), half up, computed exactly (2.05 s at 30 fps is 61.5 → 62 frames)
    assert rig.frames == frame_count(native, fps) == math.floor(Fraction(native, 20) * fps + Fraction(1, 2))
    assert rig.fps == fps
    # Output frames that fall on a native frame reproduce it; others lie between their neighbours.
    step = 20 / fps
    for i in range(rig.frames):
        s = i * step
        if abs(s - round(s)) < 1e-9 and round(s) < native:
            np.testing.assert_allclose(rig.positions[i], clip.positions[round(s)], atol=1e-5)
    dots = np.einsum("fjk,fjk->fj", rig.rotations[1:], rig.rotations[:-1])
    assert (dots >= 0).all()  # sign-continuous quaternions


def test_quaternions_sign_continuous_through_a_full_turn():
    """A root spinning 3 turns: raw quaternions (w ≥ 0) would flip sign; the rig's must not."""
    skeleton = presets()["default"]
    positions = procedural_motion(skeleton, frames=60)
    angle = np.linspace(0, 6 * np.pi, 60)
    c, s = np.cos(angle), np.sin(angle)
    yaw = np.stack([np.stack([c, 0 * c, s], -1), [[0, 1, 0]] * 60, np.stack([-s, 0 * c, c], -1)], -2)
    centred = positions - positions[:, :1]
    spun = np.einsum("fij,fkj->fki", yaw, centred) + positions[:, :1]
    rig = build_rig(MotionClip(spun.astype(np.float32), skeleton), 60)
    dots = np.einsum("fk,fk->f", rig.rotations[1:, 0], rig.rotations[:-1, 0])
    assert (dots > 0.9).all()
    assert (rig.rotations[:, 0, 0] < 0).any()  # it did pass through the w < 0 hemisphere


@pytest.mark.parametrize("seed", range(4))
def test_euler_zxy_matches_bvh_reader_convention(seed):
    """The BVH writer's angles, composed the way model/bvh.py reads ZXY channels, give back the rotation."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(50, 4))
    q[:5] = [[np.cos(a), np.sin(a), 0, 0] for a in (np.pi / 4, -np.pi / 4, np.pi / 4 + 1e-12, 0.3, 0)]  # x = ±90°
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    z, x, y = np.radians(euler_zxy_degrees(q)).T
    m = _axis_rotation(2, z) @ _axis_rotation(0, x) @ _axis_rotation(1, y)
    expected = matrix_to_quat(torch.as_tensor(m)).numpy()
    q = np.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(expected, q, atol=1e-6)


def test_proxy_mesh_faces_point_outward(rigid_clip):
    rig = build_rig(rigid_clip)
    points, normals, triangles, owner = proxy_mesh(rig)
    assert len(points) == 21 * 24 and triangles.shape == (21 * 8, 3)
    rest = rig.rest_world()
    for bone in range(21):
        j = bone + 1
        block = slice(24 * bone, 24 * (bone + 1))
        centre = points[block].mean(0)
        assert (np.einsum("vk,vk->v", normals[block], points[block] - centre) > 0).all()
        assert (owner[block] == rig.parents[j]).all()
        np.testing.assert_allclose(points[block][3::6], np.tile(rest[j], (4, 1)))


def test_registry_lists_formats_with_media_types():
    table = formats()
    assert list(table) == ["bvh", "glb", "gltf", "usdc", "usda", "json"]
    assert table["glb"].media_type == "model/gltf-binary" and table["usda"].media_type == "model/vnd.usda"
    assert all(f.extension == "." + f.name for f in table.values())
    assert get_format("usd").name == "usdc" and get_format(".GLB").name == "glb"
    assert table["bvh"].options == {"units": "cm"} and table["json"].options == {}


def test_one_frame_clip_and_numpy_seed(rigid_clip):
    clip = MotionClip(rigid_clip.positions[:1], rigid_clip.skeleton, seed=np.int64(5))
    for fmt in formats():
        assert len(write(clip, fmt, fps=60)) > 100
    doc = json.loads(write(clip, "json", fps=60))
    assert doc["frames"] == 3 and doc["seed"] == 5


def test_export_reports_metadata(rigid_clip):
    result = export(rigid_clip, "glb", fps=30)
    assert result.frames == 62 and result.fps == 30 and result.filename == "motion.glb"
    assert result.data[:4] == b"glTF" and result.fit_error_mm[0] < 0.01
    assert write(rigid_clip, "usda", fps=25).startswith(b"#usda 1.0")


def _error(call) -> list[dict]:
    with pytest.raises(ExportError) as info:
        call()
    return info.value.details


def test_bad_requests_name_the_field(rigid_clip):
    details = _error(lambda: write(rigid_clip, "fbx"))
    assert details[0]["loc"] == ["format"] and "bvh, glb, gltf, usdc, usda, json, usd" in details[0]["msg"]
    assert _error(lambda: write(rigid_clip, ["glb"]))[0]["loc"] == ["format"]  # type: ignore[arg-type]
    assert _error(lambda: write(rigid_clip, "bvh", fps=29))[0]["loc"] == ["fps"]
    assert _error(lambda: write(rigid_clip, "bvh", fps=True))[0]["loc"] == ["fps"]
    assert _error(lambda: write(rigid_clip, "bvh", units="inch"))[0]["loc"] == ["options", "units"]
    assert _error(lambda: write(rigid_clip, "glb", mesh="yes"))[0]["loc"] == ["options", "mesh"]
    assert _error(lambda: write(rigid_clip, "json", mesh=True))[0]["loc"] == ["options", "mesh"]
    nan = rigid_clip.positions.copy()
    nan[3, 4, 1] = np.nan
    assert _error(lambda: write(MotionClip(nan, rigid_clip.skeleton), "json"))[0]["loc"] == ["positions"]
    flat = rigid_clip.positions[:, :21]
    assert _error(lambda: write(MotionClip(flat, rigid_clip.skeleton), "json"))[0]["loc"] == ["positions"]
    assert _error(lambda: write(MotionClip(rigid_clip.positions, rigid_clip.skeleton, seed=1.5), "json"))[0]["loc"] == [
        "seed"
    ]
    names = ("bad name", *rigid_clip.joint_names[1:])
    clip = MotionClip(rigid_clip.positions, rigid_clip.skeleton, joint_names=names)
    assert _error(lambda: write(clip, "bvh"))[0]["loc"] == ["joint_names"]


def test_custom_joint_names_reach_every_format(rigid_clip, tmp_path):
    from pxr import Usd, UsdSkel

    names = tuple(f"J{i}_{n}" for i, n in enumerate(rigid_clip.joint_names))
    clip = MotionClip(rigid_clip.positions, rigid_clip.skeleton, joint_names=names)
    for fmt in ("bvh", "glb", "gltf", "usda", "json"):
        data = write(clip, fmt)
        assert all(n.encode() in data for n in names), fmt
    path = tmp_path / "motion.usdc"
    path.write_bytes(write(clip, "usdc"))
    stage = Usd.Stage.Open(str(path))
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    assert tuple(skeleton.GetJointNamesAttr().Get()) == names


@pytest.mark.fake_cuda
def test_rig_solve_stays_on_the_device_of_its_inputs():
    """The tensor part of the rig solve (kinematics + resampling) on a fake CUDA device: every tensor it makes
    must live there (a CPU constant mixed in raises), and it must not read data back to decide anything."""
    offsets = torch.as_tensor(np.stack([presets()[name].offsets for name in ("child", "default", "stocky")]))
    with fake_cuda():
        positions = torch.zeros(3, 41, 22, 3, dtype=torch.float64).to("cuda")
        batch = solve_rig_batch(positions, [41, 17, 1], offsets.to("cuda"), [20, 30, 60])
        outputs = (batch.rotations, batch.root_translation, batch.positions, batch.fit_error_mm)
        assert all(t.device.type == "cuda" and t.dtype == torch.float64 for t in outputs)
    assert batch.frames == (41, 26, 3) and batch.rotations.shape == (3, 41, 22, 4)
    assert batch.positions.shape == (3, 41, 22, 3) and batch.fit_error_mm.shape == (3, 2)


def test_fixed_decimals_print_what_percent_formatting_prints():
    """fixed.py against `%` itself: random magnitudes, exact halves (k / 2^n), values a hair either side of a
    half, negative zero and tiny negatives, and integers that need many digits."""
    rng = np.random.default_rng(4)
    halves = rng.integers(-(10**6), 10**6, 3000) / 2.0 ** rng.integers(1, 30, 3000)
    near_half = np.array([0.5e-6, 2.5e-6, 1.0000005, 2.0000005, 0.00000049999999, 999999.9999995])
    values = np.concatenate(
        (rng.normal(size=5000) * 10.0 ** rng.integers(-8, 6, 5000), halves, near_half, -near_half, [0.0, -0.0, -1e-9])
    )
    after = rng.choice(np.array([b" ", b"\n", b"],[", b""]), size=len(values))
    for decimals in (6, 7):
        expected = b"".join(b"%.*f%s" % (decimals, v, s) for v, s in zip(values.tolist(), after.tolist()))
        assert format_fixed(values, decimals, after) == expected
    nested = rng.normal(size=(3, 4, 2))
    np.testing.assert_allclose(json.loads(nested_json(nested, 6)), nested, rtol=0, atol=5e-7)  # shape and values


def test_a_bad_clip_in_a_batch_is_named_by_its_place(rigid_clip):
    with pytest.raises(ExportError) as error:
        build_rigs([rigid_clip, rigid_clip], [20, 23])
    assert error.value.details[0]["loc"] == ["clips", 1, "fps"]
