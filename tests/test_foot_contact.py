"""Feet after MRO (model/foot_contact.py): floor contact is kept; planted feet stay put by moving the legs
alone; bone lengths stay exact."""

import torch

from omniskel.model.features import CONTACT
from omniskel.model.foot_contact import keep_floor_contact, pin_feet
from omniskel.model.kinematics import bone_vectors, rebuild_from_directions
from omniskel.model.mro import motion_restoration
from omniskel.model.skeleton import FOOT_JOINTS, REST_DIRECTIONS, presets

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


def walking_clip(frames: int = 30, step: float = 0.03) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The default skeleton standing with knees slightly bent, gliding +x by `step` metres per frame (its feet
    slide along); exact bone lengths; contact features all 0. Returns (positions (T, 22, 3), features, lengths)."""
    lengths = torch.from_numpy(presets()["default"].bone_lengths).float()
    directions = torch.as_tensor(REST_DIRECTIONS).float().clone()
    for knee, ankle in ((4, 7), (5, 8)):  # thigh forward-down, shin back-down: a bent knee
        directions[knee] = torch.nn.functional.normalize(torch.tensor([0.0, -1.0, 0.25]), dim=0)
        directions[ankle] = torch.nn.functional.normalize(torch.tensor([0.0, -1.0, -0.25]), dim=0)
    pose = rebuild_from_directions(directions, lengths, torch.zeros(3))
    pose[:, 1] -= pose[list(FOOT_JOINTS), 1].min() - 0.01  # feet 1 cm above the floor
    glide = torch.zeros(frames, 1, 3)
    glide[:, 0, 0] = step * torch.arange(frames)
    return pose + glide, torch.zeros(frames, 22, 21), lengths


def test_a_planted_foot_is_held_by_the_leg_alone():
    """pin_feet: inside a contact run (past the ease-in) the left ankle and toe stay put in the floor plane
    while the body glides on; only the left leg moves, and every bone keeps its length."""
    from omniskel.model.foot_contact import PIN_BLEND_FRAMES, PIN_SMOOTH_FRAMES

    positions, features, lengths = walking_clip(50, step=0.015)  # the leg reaches ±15 cm around the hold
    features[15:35, [LEFT_ANKLE, LEFT_FOOT], CONTACT] = 1.0
    pinned = pin_feet(positions, features, lengths)
    settle = int(3 * PIN_SMOOTH_FRAMES)  # the smoothed held path is flat once the kernel sees only the run
    for joint in (LEFT_ANKLE, LEFT_FOOT):
        held = pinned[15 + settle : 35 - settle, joint, [0, 2]]
        assert (held - held[:1]).abs().max() < 1e-3, joint
    assert (positions[15:35, LEFT_ANKLE, 0] - positions[15, LEFT_ANKLE, 0]).abs().max() > 0.25  # it slid before
    left_leg = [4, 7, 10]  # knee, ankle, toe: the hip stays
    others = [j for j in range(22) if j not in left_leg]
    assert torch.equal(pinned[:, others], positions[:, others])
    before = 15 - PIN_BLEND_FRAMES - settle - 1  # frames the eased, smoothed pin never reaches
    assert torch.allclose(pinned[:before], positions[:before], atol=1e-6)
    bones = bone_vectors(pinned).norm(dim=-1)[:, 1:]
    assert torch.allclose(bones, lengths[1:].expand_as(bones), atol=1e-5)


def test_no_contact_or_a_lifted_foot_changes_nothing():
    positions, features, lengths = walking_clip()
    assert torch.equal(pin_feet(positions, features, lengths), positions)
    features[:, LEFT_ANKLE, CONTACT] = 1.0
    lifted = positions.clone()
    lifted[..., 1] += 0.5  # a contact label on a foot in the air is ignored
    assert torch.equal(pin_feet(lifted, features, lengths), lifted)


def test_pinning_cuts_skating_without_adding_jerk_beyond_the_real_motions_level():
    """On the gliding clip with both feet planted throughout (12 frames: the held feet stay within the legs'
    reach), the skating ratio drops from every step to none, and the pinned legs' jerk stays small."""
    from omniskel.model.metrics import foot_skating_ratio, jitter

    positions, features, lengths = walking_clip(12)
    features[:, list(FOOT_JOINTS), CONTACT] = 1.0
    pinned = pin_feet(positions, features, lengths)
    assert float(foot_skating_ratio(positions)) == 1.0 and float(foot_skating_ratio(pinned)) == 0.0
    assert float(jitter(pinned)) < 5.0  # m/s³; real motions average ~59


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
