"""MRO (paper Algorithm 1): exact bone lengths, idempotence, untouched root, directions kept, degenerate bones."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.features import motion_features, positions_from_features
from omniskel.model.kinematics import bone_vectors, rebuild_from_directions
from omniskel.model.metrics import mpjpe, skeleton_error_mm
from omniskel.model.mro import DEGENERATE_EPS, motion_restoration, rotation_restoration
from omniskel.model.skeleton import BONE_NAMES, PARENTS, REST_DIRECTIONS, presets, resolve_skeleton

PRESET_NAMES = sorted(presets())


@st.composite
def skeleton_lengths(draw) -> np.ndarray:
    """(22,) bone lengths of a valid skeleton: a preset × a random per-bone scale in [0.5, 1.5]."""
    preset = draw(st.sampled_from(PRESET_NAMES))
    scales = draw(st.lists(st.floats(0.5, 1.5), min_size=21, max_size=21))
    base = presets()[preset].bone_lengths
    skeleton = resolve_skeleton(
        {
            "preset": preset,
            "bone_lengths": {b: float(base[j + 1] * s) for j, (b, s) in enumerate(zip(BONE_NAMES, scales))},
        }
    )
    return skeleton.bone_lengths


@st.composite
def noisy_motion(draw) -> tuple[np.ndarray, np.ndarray]:
    """(B, T, 22, 3) positions: a random skeleton's rest pose, per-joint noise, a wandering root; (B, 22)
    target lengths (another random skeleton per sequence)."""
    batch = draw(st.integers(1, 3))
    frames = draw(st.integers(1, 30))
    noise = draw(st.floats(0.0, 0.3))
    travel = draw(st.floats(0.0, 3.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    source = [draw(skeleton_lengths()) for _ in range(batch)]
    rest = np.stack([presets()["default"].from_lengths(s).rest_positions() for s in source])  # (B, 22, 3)
    root = np.cumsum(rng.normal(size=(batch, frames, 1, 3)), axis=1)
    root *= travel / max(1.0, float(np.abs(root).max()))
    positions = rest[:, None] + root + noise * rng.normal(size=(batch, frames, 22, 3))
    targets = np.stack([draw(skeleton_lengths()) for _ in range(batch)])
    return positions, targets


def lengths_of(positions: torch.Tensor) -> torch.Tensor:
    return bone_vectors(positions).norm(dim=-1)


def unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True)


@settings(max_examples=60, deadline=None)
@given(noisy_motion(), st.sampled_from([torch.float32, torch.float64]))
def test_bone_lengths_exact_root_kept_and_idempotent(motion, dtype):
    positions, targets = (torch.tensor(a, dtype=dtype) for a in motion)
    restored = motion_restoration(positions, targets)
    assert restored.dtype == dtype and restored.shape == positions.shape
    assert torch.isfinite(restored).all()
    error = (lengths_of(restored)[..., 1:] - targets[:, None, 1:]).abs().max()
    assert error <= 1e-6
    assert torch.equal(restored[..., 0, :], positions[..., 0, :])
    again = motion_restoration(restored, targets)
    assert (again - restored).abs().max() <= 1e-6


@settings(max_examples=40, deadline=None)
@given(noisy_motion())
def test_bone_directions_are_kept(motion):
    """Algorithm 1 step 2: each output bone points where the predicted bone pointed."""
    positions, targets = (torch.tensor(a) for a in motion)
    restored = motion_restoration(positions, targets)
    assert (unit(bone_vectors(restored)[..., 1:, :]) - unit(bone_vectors(positions)[..., 1:, :])).abs().max() < 1e-9


@settings(max_examples=30, deadline=None)
@given(noisy_motion())
def test_matches_the_ancestor_matrix_rebuild(motion):
    """The flat two-matmul form is the same computation as kinematics.rebuild_from_directions."""
    positions, targets = (torch.tensor(a) for a in motion)
    vec = bone_vectors(positions)
    directions = vec / vec.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    expected = rebuild_from_directions(directions, targets[:, None, :], positions[..., 0, :])
    assert (motion_restoration(positions, targets) - expected).abs().max() < 1e-12


def test_batch_equals_per_sequence():
    rng = np.random.default_rng(0)
    rest = torch.tensor(presets()["default"].rest_positions())
    positions = rest + 0.05 * torch.tensor(rng.normal(size=(4, 10, 22, 3)))
    targets = torch.stack([torch.tensor(presets()[name].bone_lengths) for name in PRESET_NAMES[:4]])
    batched = motion_restoration(positions, targets)
    for b in range(len(targets)):
        assert torch.allclose(batched[b], motion_restoration(positions[b], targets[b]), atol=1e-12)


def test_numpy_lengths_and_unbatched_input():
    skeleton = presets()["default"]
    positions = torch.tensor(skeleton.rest_positions(), dtype=torch.float32)[None] * 1.1  # (1, 22, 3)
    restored = motion_restoration(positions, skeleton.bone_lengths)
    assert torch.allclose(restored[0], torch.tensor(skeleton.rest_positions(), dtype=torch.float32), atol=1e-6)


def collapse(positions: torch.Tensor, joint: int, frames: list[int]) -> None:
    """Make bone `joint` zero-length in `frames` (the child sits on its parent), in place."""
    positions[frames, joint] = positions[frames, PARENTS[joint]]


def test_zero_length_bone_uses_previous_frame_then_rest_direction():
    skeleton = presets()["default"]
    rng = np.random.default_rng(1)
    positions = torch.tensor(skeleton.rest_positions()) + 0.05 * torch.tensor(rng.normal(size=(8, 22, 3)))
    knee = BONE_NAMES.index("left_knee") + 1
    elbow = BONE_NAMES.index("right_elbow") + 1
    collapse(positions, knee, [3, 4, 7])
    collapse(positions, elbow, [0, 1, 2])
    restored = motion_restoration(positions, skeleton.bone_lengths)
    assert torch.isfinite(restored).all()
    assert (lengths_of(restored)[:, 1:] - torch.tensor(skeleton.bone_lengths[1:])).abs().max() < 1e-9
    out = unit(bone_vectors(restored))
    given = unit(bone_vectors(positions))
    for frame in (3, 4):
        assert torch.allclose(out[frame, knee], given[2, knee])
    assert torch.allclose(out[7, knee], given[6, knee])
    rest = torch.tensor(REST_DIRECTIONS[elbow])
    for frame in (0, 1, 2):  # no earlier valid frame: the rest direction
        assert torch.allclose(out[frame, elbow], rest)
    assert torch.allclose(out[3:, elbow], given[3:, elbow])


def test_bone_zero_in_every_frame_takes_rest_direction_in_a_batch():
    skeleton = presets()["default"]
    positions = torch.tensor(skeleton.rest_positions()).repeat(2, 5, 1, 1)  # (2, 5, 22, 3)
    positions[1, :, 15] = positions[1, :, 12]  # head on the neck in every frame of sequence 1
    positions[0, 2:, 15] = positions[0, 2:, 12]
    positions[0, :2, 15] += torch.tensor([0.0, 0.0, 0.1])  # sequence 0: head tilted forward first
    restored = motion_restoration(positions, torch.tensor(skeleton.bone_lengths))
    out = unit(bone_vectors(restored))
    assert torch.allclose(out[1, :, 15], torch.tensor(REST_DIRECTIONS[15]).expand(5, 3))
    assert torch.allclose(out[0, 2:, 15], out[0, 1, 15].expand(3, 3))  # fill stays inside its sequence
    assert not torch.allclose(out[0, 1, 15], torch.tensor(REST_DIRECTIONS[15]))


@settings(max_examples=40, deadline=None)
@given(noisy_motion(), st.integers(0, 2**32 - 1), st.floats(0.0, 0.6))
def test_degenerate_bones_never_give_nan(motion, seed, share):
    """Any pattern of collapsed bones: finite output, exact lengths, and each collapsed bone points as the
    same bone did at its last earlier valid frame (or the rest direction)."""
    positions, targets = (torch.tensor(a) for a in motion)
    rng = np.random.default_rng(seed)
    collapsed = torch.tensor(rng.random(positions.shape[:-1]) < share)  # (B, T, 22)
    collapsed[..., 0] = False
    for j in range(1, 22):  # parents first, so a collapsed bone stays collapsed
        positions[..., j, :] = torch.where(collapsed[..., j, None], positions[..., PARENTS[j], :], positions[..., j, :])
    restored = motion_restoration(positions, targets)
    assert torch.isfinite(restored).all()
    assert torch.equal(restored[..., 0, :], positions[..., 0, :])
    assert (lengths_of(restored)[..., 1:] - targets[:, None, 1:]).abs().max() < 1e-9
    out = unit(bone_vectors(restored))
    for b, t, j in collapsed.nonzero().tolist():
        earlier = [f for f in range(t) if not collapsed[b, f, j]]
        expected = out[b, earlier[-1], j] if earlier else torch.tensor(REST_DIRECTIONS[j])
        assert torch.allclose(out[b, t, j], expected)


@pytest.mark.parametrize("eps", [DEGENERATE_EPS, 1e-3])
def test_eps_sets_the_degenerate_threshold(eps):
    skeleton = presets()["default"]
    positions = torch.tensor(skeleton.rest_positions()).repeat(2, 1, 1)
    positions[1, 4] = positions[1, 1] + torch.tensor([5e-4, 0.0, 0.0])  # a 0.5 mm left thigh
    out = unit(bone_vectors(motion_restoration(positions, torch.tensor(skeleton.bone_lengths), eps=eps)))
    expected = out[0, 4] if eps > 5e-4 else torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    assert torch.allclose(out[1, 4], expected)


def test_nan_joint_is_a_degenerate_bone():
    """A NaN predicted joint spoils its bone and its children's: they take the previous frame's directions."""
    skeleton = presets()["default"]
    positions = torch.tensor(skeleton.rest_positions()).repeat(3, 1, 1)
    positions[0, 18] += torch.tensor([0.0, 0.05, 0.0])  # left elbow raised in frame 0
    positions[1, 18] = math.nan
    restored = motion_restoration(positions, skeleton.bone_lengths)
    assert torch.isfinite(restored).all()
    out = unit(bone_vectors(restored))
    assert torch.allclose(out[1, [18, 20]], out[0, [18, 20]])
    assert torch.allclose(restored[1, :18], positions[1, :18])


def test_rotation_restoration_rebuilds_real_motion(tiny_dataset):
    """On real features the rotation-based restoration gives back the motion (mm-level) with exact bones."""
    ds = SkeleMotion(tiny_dataset, "test")
    for m in range(len(ds)):
        positions, lengths = ds.sequence(int(ds.sequences_of[m][-1]))  # a random (non-corpus) skeleton
        positions, lengths = torch.from_numpy(positions).double()[None], torch.from_numpy(lengths).double()[None]
        features = motion_features(positions, lengths)
        restored = rotation_restoration(features, lengths)
        assert float(mpjpe(restored, positions_from_features(features))) < 0.005
        assert float(skeleton_error_mm(restored, lengths)) < 1e-6
        # the root rotation's facing-frame encoding is undone: a wrong heading would move every joint
        assert float((restored - positions_from_features(features)).norm(dim=-1).max()) < 0.02
