"""Feet after MRO (model/foot_contact.py): floor contact is kept; planted feet stay put; nothing else about
the pose changes."""

import torch

from omniskel.model.features import CONTACT
from omniskel.model.foot_contact import keep_floor_contact, lock_feet
from omniskel.model.kinematics import bone_vectors
from omniskel.model.mro import motion_restoration
from omniskel.model.skeleton import FOOT_JOINTS, presets

LEFT_ANKLE, LEFT_FOOT = FOOT_JOINTS[0], FOOT_JOINTS[1]


def sliding_clip(frames: int = 12) -> tuple[torch.Tensor, torch.Tensor]:
    """A rigid random pose standing on the floor, gliding +x at 3 cm per frame; contact features all 0."""
    torch.manual_seed(0)
    pose = torch.randn(22, 3) * 0.3
    pose[:, 1] = pose[:, 1] - pose[:, 1].min() + 0.02  # lowest joint 2 cm above the floor
    pose[list(FOOT_JOINTS), 1] = 0.03  # feet on the floor
    glide = torch.zeros(frames, 1, 3)
    glide[:, 0, 0] = 0.03 * torch.arange(frames)
    return pose + glide, torch.zeros(frames, 22, 21)


def test_planted_foot_is_held_and_pose_is_kept():
    positions, features = sliding_clip()
    features[:, LEFT_ANKLE, CONTACT] = 1.0
    locked = lock_feet(positions, features, smooth=0)
    ankle = locked[:, LEFT_ANKLE, [0, 2]]
    assert torch.allclose(ankle, ankle[:1].expand_as(ankle), atol=1e-6)
    assert torch.allclose(bone_vectors(locked), bone_vectors(positions), atol=1e-6)  # same pose and lengths
    assert torch.equal(locked[..., 1], positions[..., 1])  # heights untouched


def test_no_contact_or_lifted_foot_changes_nothing():
    positions, features = sliding_clip()
    assert torch.equal(lock_feet(positions, features), positions)
    features[:, LEFT_ANKLE, CONTACT] = 1.0
    lifted = positions.clone()
    lifted[..., 1] += 0.5  # a contact label on a foot in the air is ignored
    assert torch.equal(lock_feet(lifted, features), lifted)


def test_contact_only_in_later_frames_leaves_earlier_frames():
    positions, features = sliding_clip()
    features[6:, LEFT_FOOT, CONTACT] = 1.0
    locked = lock_feet(positions, features, smooth=0)
    assert torch.equal(locked[:7], positions[:7])  # the first locked step is 6 → 7
    foot = locked[6:, LEFT_FOOT, [0, 2]]
    assert torch.allclose(foot, foot[:1].expand_as(foot), atol=1e-6)


def test_smoothed_lock_takes_the_jerk_out_of_the_lock_start():
    """The default shift smoothing (σ = LOCK_SMOOTH_FRAMES) eases into a lock instead of stopping the body
    dead: far less jerk than the raw lock, and once eased in the foot is held as firmly."""
    from omniskel.model.foot_contact import LOCK_SMOOTH_FRAMES
    from omniskel.model.metrics import jitter

    positions, features = sliding_clip(frames=30)
    features[10:, LEFT_FOOT, CONTACT] = 1.0
    raw, smoothed = lock_feet(positions, features, smooth=0), lock_feet(positions, features)
    assert float(jitter(smoothed)) < 0.5 * float(jitter(raw))
    settled = 10 + int(3 * LOCK_SMOOTH_FRAMES) + 1
    foot = smoothed[settled:, LEFT_FOOT, [0, 2]]
    assert torch.allclose(foot, foot[:1].expand_as(foot), atol=1e-3)
    assert torch.allclose(bone_vectors(smoothed), bone_vectors(positions), atol=1e-6)


def test_batched_equals_single():
    positions, features = sliding_clip()
    features[::2, LEFT_ANKLE, CONTACT] = 1.0
    batch = torch.stack((positions, positions.flip(0)))
    feats = torch.stack((features, features.flip(0)))
    out = lock_feet(batch, feats)
    assert torch.allclose(out[0], lock_feet(positions, features))
    assert torch.allclose(out[1], lock_feet(positions.flip(0), features.flip(0)))


def test_floor_contact_puts_the_feet_back_where_the_decoder_had_them():
    """A prediction whose legs are 10 % too long with its feet on the floor: MRO shortens the legs from the
    root, so the feet float; keep_floor_contact brings the lowest foot back to the floor in every frame,
    with one vertical shift (bone lengths and horizontal motion untouched)."""
    lengths = torch.from_numpy(presets()["default"].bone_lengths).float()
    positions, _ = sliding_clip(8)
    legs = torch.tensor([1, 2, 4, 5, 7, 8, 10, 11])  # hips, knees, ankles, feet
    long_legs = lengths.clone()
    long_legs[legs] *= 1.1
    predicted = motion_restoration(positions, long_legs)
    predicted[..., 1] -= predicted[..., list(FOOT_JOINTS), 1].amin(-1, keepdim=True)  # feet on the floor
    restored = motion_restoration(predicted, lengths[None].expand(8, 22))
    assert restored[..., list(FOOT_JOINTS), 1].amin(-1).min() > 0.01  # floating after MRO
    grounded = keep_floor_contact(restored, predicted)
    assert grounded[..., list(FOOT_JOINTS), 1].amin(-1).abs().max() < 1e-5
    assert torch.allclose(bone_vectors(grounded), bone_vectors(restored), atol=1e-6)
    assert torch.equal(grounded[..., [0, 2]], restored[..., [0, 2]])
    shift = grounded[..., 1] - restored[..., 1]
    assert torch.allclose(shift, shift[:1, :1].expand_as(shift), atol=1e-6)  # one shift for the clip


def test_floor_contact_is_per_clip_in_a_batch():
    positions, _ = sliding_clip(6)
    batch = torch.stack([positions, positions + torch.tensor([0.0, 0.2, 0.0])])  # the second floats 20 cm
    grounded = keep_floor_contact(batch, positions.expand(2, -1, -1, -1))
    assert torch.allclose(grounded[1], positions, atol=1e-6) and torch.allclose(grounded[0], positions, atol=1e-6)
