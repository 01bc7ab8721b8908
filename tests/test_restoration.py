"""The served restoration (model/restoration.py): MRO with rotation-based torso directions keeps every length
exact; floor contact is kept; planted feet stay put by moving the legs alone; a batch restores each clip exactly
as it does alone; the options come from the bundle or the settings."""

import json
from types import SimpleNamespace

import pytest
import torch

from omniskel.model.bundle import DEFAULT_BUNDLE, BundleError
from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.features import CONTACT, motion_features, positions_from_features
from omniskel.model.kinematics import bone_vectors, rebuild_from_directions
from omniskel.model.metrics import floor_contact, lowest_foot_joints
from omniskel.model.mro import motion_restoration, rotation_restoration
from omniskel.model.pipeline import bundle_restoration
from omniskel.model.restoration import (
    PIN_BLEND_FRAMES,
    PIN_SMOOTH_FRAMES,
    ROTATION_DIRECTION_BONES,
    STRIDE_HOLD_FRAMES,
    RestorationOptions,
    ground_feet,
    keep_floor_contact,
    mixed_mro,
    pin_feet,
    plant_strides,
    restoration_from_dict,
    restore,
    rotation_bone_vectors,
    smooth_in_time,
)
from omniskel.model.skeleton import FOOT_JOINTS, JOINT_NAMES, REST_DIRECTIONS, presets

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


def pin_one(positions: torch.Tensor, features: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """pin_feet on one clip (T, 22, 3), as a batch of one."""
    return pin_feet(positions[None], features[None], lengths[None])[0]


def test_a_planted_foot_is_held_by_the_leg_alone():
    """pin_feet: inside a contact run (past the ease-in) the left ankle and toe stay put in the floor plane
    while the body glides on; only the left leg moves, and every bone keeps its length."""
    positions, features, lengths = walking_clip(50, step=0.015)  # the leg reaches ±15 cm around the hold
    features[15:35, [LEFT_ANKLE, LEFT_FOOT], CONTACT] = 1.0
    pinned = pin_one(positions, features, lengths)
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
    assert torch.equal(pin_one(positions, features, lengths), positions)
    features[:, LEFT_ANKLE, CONTACT] = 1.0
    lifted = positions.clone()
    lifted[..., 1] += 0.5  # a contact label on a foot in the air is ignored
    assert torch.equal(pin_one(lifted, features, lengths), lifted)


def ground_one(positions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """ground_feet on one clip (T, 22, 3), as a batch of one."""
    return ground_feet(positions[None], lengths[None])[0]


UP = torch.tensor([0.0, 1.0, 0.0])
LEG_JOINTS = [4, 5, 7, 8, 10, 11]  # knees, ankles, toes: what the legs' IK moves besides the body's offset


def test_still_feet_are_put_on_the_floor_and_moving_feet_keep_their_height():
    """ground_feet lowers the body once per clip. Standing still 5 cm above the floor: the whole body comes down
    5 cm, both feet on the floor. Gliding at 1 m/s 5 cm up (never still): the body comes down as much, and the
    bent legs keep the moving feet where they were. Every bone keeps its length."""
    standing, _, lengths = walking_clip(20, step=0.0)
    standing = standing + 0.04 * UP  # lowest foot joint 5 cm up
    grounded = ground_one(standing, lengths)
    torch.testing.assert_close(grounded, standing - 0.05 * UP, rtol=0, atol=1e-5)
    gliding, _, _ = walking_clip(20, step=0.05)
    gliding = gliding + 0.04 * UP
    kept = ground_one(gliding, lengths)
    body = [j for j in range(22) if j not in LEG_JOINTS]
    torch.testing.assert_close(kept[:, body], gliding[:, body] - 0.05 * UP, rtol=0, atol=1e-6)
    torch.testing.assert_close(kept[:, list(FOOT_JOINTS)], gliding[:, list(FOOT_JOINTS)], rtol=0, atol=1e-5)
    for out in (grounded, kept):
        bones = bone_vectors(out).norm(dim=-1)[:, 1:]
        assert torch.allclose(bones, lengths[1:].expand_as(bones), atol=1e-5)


def test_a_foot_under_the_floor_is_lifted_and_a_raised_still_foot_stays_up():
    """A gliding body sinking 3 cm in frames 10–19 (toes 2 cm under the floor): each leg lifts its foot back
    onto the floor (the knee bent, the foot turned up about the ankle). Standing on the left foot with the right
    one held still 30 cm up: the left foot goes onto the floor, the raised one is not pulled down."""
    sinking, _, lengths = walking_clip(30, step=0.03)
    sinking[10:20, :, 1] -= 0.03
    assert float(sinking[:, list(FOOT_JOINTS), 1].min()) < -0.019
    lifted = ground_one(sinking, lengths)
    assert float(lifted[:, list(FOOT_JOINTS), 1].min()) > -1e-6
    bones = bone_vectors(lifted).norm(dim=-1)[:, 1:]
    assert torch.allclose(bones, lengths[1:].expand_as(bones), atol=1e-5)
    one_leg, _, _ = walking_clip(20, step=0.0)  # left foot's lowest joint 1 cm up
    one_leg[:, [5, 8, 11], 1] += 0.3  # right knee, ankle, toe raised (the IK gives the thigh its length back)
    out = ground_one(one_leg, lengths)
    assert float(out[:, [LEFT_ANKLE, LEFT_FOOT], 1].amin(-1).abs().max()) < 1e-5
    torch.testing.assert_close(out[:, [8, 11], 1], one_leg[:, [8, 11], 1], rtol=0, atol=1e-5)  # where it was


def test_pinning_cuts_skating_without_adding_jerk_beyond_the_real_motions_level():
    """On the gliding clip with both feet planted throughout (12 frames: the held feet stay within the legs'
    reach), the skating ratio drops from every step to none, and the pinned legs' jerk stays small."""
    from omniskel.model.metrics import foot_skating_ratio, jitter

    positions, features, lengths = walking_clip(12)
    features[:, list(FOOT_JOINTS), CONTACT] = 1.0
    pinned = pin_one(positions, features, lengths)
    assert float(foot_skating_ratio(positions)) == 1.0 and float(foot_skating_ratio(pinned)) == 0.0
    assert float(jitter(pinned)) < 5.0  # m/s³; real motions average ~59


def gliding_run(frames: int = 48, knee_forward: float = 0.6, period: int = 12) -> tuple[torch.Tensor, torch.Tensor]:
    """The default skeleton, knees well bent, its feet 4 cm above the floor, gliding +z at 2 ± 1 m/s (slowest at
    frames 6, 6 + period, …): its feet slow down but never stop (a decoded run's). Returns (positions, lengths)."""
    lengths = torch.from_numpy(presets()["default"].bone_lengths).float()
    directions = torch.as_tensor(REST_DIRECTIONS).float().clone()
    for knee, ankle in ((4, 7), (5, 8)):
        directions[knee] = torch.nn.functional.normalize(torch.tensor([0.0, -1.0, knee_forward]), dim=0)
        directions[ankle] = torch.nn.functional.normalize(torch.tensor([0.0, -1.0, -knee_forward]), dim=0)
    pose = rebuild_from_directions(directions, lengths, torch.zeros(3))
    pose[:, 1] -= pose[list(FOOT_JOINTS), 1].min() - 0.04
    speed = 2.0 - torch.cos(2 * torch.pi * (torch.arange(frames) - 6) / period)  # m/s, 1 at its slowest
    travel = torch.cat((torch.zeros(1), torch.cumsum(speed[:-1], 0) / 20))
    return pose + travel[:, None, None] * torch.tensor([0.0, 0.0, 1.0]), lengths


def test_a_gliding_foot_is_planted_at_its_slowest_by_the_leg_alone():
    """plant_strides: the feet of a gliding body (never slower than 1 m/s, 4 cm up: never planted) are held still
    on the floor around each slowest frame, for several steps, by floor_contact's own measure; only the legs
    below the hips move, every bone keeps its length and no foot joint goes under the floor."""
    positions, lengths = gliding_run()
    assert float(floor_contact(positions)["planted_share"]) == 0.0
    planted = plant_strides(positions[None], lengths[None])[0]
    height, speed = lowest_foot_joints(planted)  # (T−1, 2)
    still = (speed < 1e-3) & (height.abs() < 1e-5)  # held: not merely slower than floor_contact's 0.5 m/s
    for slowest in (6, 18, 30, 42):  # every speed minimum, both feet: held STRIDE_HOLD_FRAMES either side
        assert bool(still[slowest - STRIDE_HOLD_FRAMES : slowest + STRIDE_HOLD_FRAMES].all()), slowest
    assert float(floor_contact(planted)["planted_share"]) == pytest.approx(24 / 47)  # 4 holds of 6 steps
    others = [j for j in range(22) if j not in LEG_JOINTS]
    assert torch.equal(planted[:, others], positions[:, others])
    bones = bone_vectors(planted).norm(dim=-1)[:, 1:]
    assert torch.allclose(bones, lengths[1:].expand_as(bones), atol=1e-5)
    assert float(planted[:, list(FOOT_JOINTS), 1].min()) > -1e-6


def test_holds_close_together_leave_frames_to_move_between_them():
    """Slowest moments 6 frames apart: held ±3 frames each, two holds would meet and the foot would jump from one
    held point to the next in a step (12 m/s); the holds stop short, so the foot moves between them over a few
    steps, never faster than twice the body."""
    positions, lengths = gliding_run(period=6)
    _, speed = lowest_foot_joints(plant_strides(positions[None], lengths[None])[0])
    assert float(floor_contact(positions)["planted_share"]) == 0.0 and float((speed < 1e-3).float().mean()) > 0.25
    assert float(speed.max()) < 2 * 3.0  # the body's fastest: 3 m/s


def test_a_foot_standing_or_out_of_the_legs_reach_is_not_held():
    """A foot already planted (standing still on the floor) is left exactly as it is, and so is a gliding foot the
    straight leg could only reach by stretching (knees straight: the held point leaves MAX_REACH at once), and a
    clip of one frame."""
    standing, _, lengths = walking_clip(30, step=0.0)
    assert torch.equal(plant_strides(standing[None], lengths[None])[0], standing)
    straight, lengths = gliding_run(knee_forward=0.0)
    assert torch.equal(plant_strides(straight[None], lengths[None])[0], straight)
    gliding, _ = gliding_run()
    assert torch.equal(plant_strides(gliding[None, :1], lengths[None])[0], gliding[:1])  # no step to plant


def test_planting_strides_in_a_batch_is_each_clip_planted_alone():
    """plant_strides on a padded batch: the padding (the last frame repeated: a foot standing still) is never a
    stance and never held, and the smoothing reflects at each clip's own last frame."""
    frames = [20, 33, 48]
    clips = [gliding_run(f)[0] for f in frames]
    lengths = gliding_run(1)[1].expand(len(frames), -1)
    padded = torch.stack([torch.cat((c, c[-1:].expand(48 - len(c), -1, -1))) for c in clips])
    together = plant_strides(padded, lengths, frames)
    for k, f in enumerate(frames):
        alone = plant_strides(padded[k : k + 1, :f], lengths[k : k + 1])[0]
        torch.testing.assert_close(together[k, :f], alone, rtol=0, atol=1e-6, msg=f"clip {k}")
        assert not torch.equal(alone, padded[k, :f])  # its feet were planted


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


def test_mro_then_floor_contact_exact_lengths_feet_on_the_floor_and_padding_never_leaks():
    """MRO then floor contact on a noisy pose sequence whose feet touch the floor: exact bone lengths, the lowest
    foot back on the floor, and a clip padded with garbage frames restores its real frames exactly as alone."""
    torch.manual_seed(0)
    lengths = torch.from_numpy(presets()["default"].bone_lengths).float()
    rest = rebuild_from_directions(torch.as_tensor(REST_DIRECTIONS).float(), lengths * 1.1, torch.tensor([0, 0.9, 0]))
    sway = 0.1 * torch.sin(torch.linspace(0, 6, 40))[:, None, None] * torch.tensor([1.0, 0.0, 0.0])
    noisy = (rest + sway + 0.01 * torch.randn(40, 22, 3))[None]  # (1, 40, 22, 3), legs 10 % too long
    noisy[..., 1] -= noisy[..., list(FOOT_JOINTS), 1].amin(-1, keepdim=True)  # lowest foot on the floor
    served = keep_floor_contact(mixed_mro(noisy, lengths[None]), noisy)
    bones = bone_vectors(served).norm(dim=-1)[..., 1:]
    assert torch.allclose(bones, lengths[1:].expand_as(bones), atol=1e-5)
    gap = noisy[..., list(FOOT_JOINTS), 1].amin(-1) - served[..., list(FOOT_JOINTS), 1].amin(-1)
    assert float(gap.median().abs()) < 1e-6 and float(motion_restoration(noisy, lengths[None])[..., 1].min()) > 0.02
    padded = torch.cat([noisy, torch.full((1, 10, 22, 3), 5.0)], dim=1)
    together = keep_floor_contact(mixed_mro(padded, lengths[None]), padded, frames=[40])
    assert torch.allclose(together[:, :40], served, atol=1e-6)


@pytest.mark.parametrize("weight", ["served", 0.5])
def test_rotation_bone_vectors_are_the_rotation_based_restorations_bones(tiny_dataset, weight):
    """The served restoration's partial forward kinematics gives exactly the bone vectors of the full
    rotation-based restoration on the bones it mixes in, and zero on the rest."""
    options = RestorationOptions() if weight == "served" else RestorationOptions(rotation_weight=weight)
    ds = SkeleMotion(tiny_dataset, "test")
    positions, lengths = ds.sequence(int(ds.sequences_of[0][-1]))
    positions, lengths = torch.from_numpy(positions).double()[None], torch.from_numpy(lengths).double()[None]
    features = motion_features(positions, lengths) + 0.05 * torch.randn(1, len(positions[0]) - 1, 22, 21).double()
    full = bone_vectors(rotation_restoration(features, lengths))
    partial = rotation_bone_vectors(features, lengths, options.rotated_bones())
    mixed = options.bone_weights() > 0
    assert torch.allclose(partial[..., mixed, :], full[..., mixed, :], atol=1e-9)
    assert not partial[..., ~mixed, :].any()


def test_mixed_mro_blends_bone_directions_with_the_rotation_based_restoration():
    """rotation_weight w mixes the two restorations' unit bone directions: w = 0 is plain MRO, w = 1 takes
    the rotation-based directions, w = ½ bisects them; bone lengths stay exact and the weight needs its input."""
    torch.manual_seed(1)
    lengths = torch.from_numpy(presets()["tall_adult"].bone_lengths).float()[None]
    rest = rebuild_from_directions(torch.as_tensor(REST_DIRECTIONS).float(), lengths[0], torch.tensor([0, 1.0, 0]))
    predicted = (rest + 0.02 * torch.randn(30, 22, 3))[None]  # (1, 30, 22, 3)
    rotated = motion_restoration((rest + 0.05 * torch.randn(30, 22, 3))[None], lengths)  # (1, 30, 22, 3)

    def directions(p):
        v = bone_vectors(p)[..., 1:, :]
        return v / v.norm(dim=-1, keepdim=True)

    plain = motion_restoration(predicted, lengths)
    assert torch.allclose(mixed_mro(predicted, lengths, bone_vectors(rotated), 0.0), plain, atol=1e-6)
    for w in (0.5, 1.0):
        out = mixed_mro(predicted, lengths, bone_vectors(rotated), w)
        bones = bone_vectors(out).norm(dim=-1)[..., 1:]
        assert torch.allclose(bones, lengths[:, None, 1:].expand_as(bones), atol=1e-5)
        to_rot = (directions(out) * directions(rotated)).sum(-1)
        to_mro = (directions(out) * directions(motion_restoration(predicted, lengths))).sum(-1)
        if w == 1.0:
            assert float(to_rot.min()) > 1 - 1e-5
        else:
            assert torch.allclose(to_rot, to_mro, atol=1e-4)
    with pytest.raises(ValueError, match="rotation-based bone vectors"):  # a weight needs them
        mixed_mro(predicted, lengths, rotation_weight=0.5)


def test_served_weights_take_rotation_directions_on_the_torso_bones_only():
    """The served weights (RestorationOptions()): the torso and girdle bones take the rotation-based directions, every limb bone
    keeps MRO's, and all lengths stay exact. Unknown bone names are refused."""
    torch.manual_seed(2)
    lengths = torch.from_numpy(presets()["child"].bone_lengths).float()[None]
    rest = rebuild_from_directions(torch.as_tensor(REST_DIRECTIONS).float(), lengths[0], torch.tensor([0, 0.6, 0]))
    predicted = (rest + 0.02 * torch.randn(20, 22, 3))[None]
    rotated = motion_restoration((rest + 0.05 * torch.randn(20, 22, 3))[None], lengths)
    out = mixed_mro(predicted, lengths, bone_vectors(rotated), RestorationOptions().bone_weights())

    def directions(p):
        v = bone_vectors(p)
        return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-9)

    to_rot = (directions(out) * directions(rotated)).sum(-1)  # (1, 20, 22)
    to_mro = (directions(out) * directions(motion_restoration(predicted, lengths))).sum(-1)
    for j, name in enumerate(JOINT_NAMES[1:], start=1):
        agree = to_rot if name in ROTATION_DIRECTION_BONES else to_mro
        assert float(agree[..., j].min()) > 1 - 1e-5, name
    bones = bone_vectors(out).norm(dim=-1)[..., 1:]
    assert torch.allclose(bones, lengths[:, None, 1:].expand_as(bones), atol=1e-5)
    with pytest.raises(ValueError, match="unknown bones: elbow"):
        RestorationOptions(rotation_weight={"elbow": 1.0})


def decoded_batch(frames: list[int], seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoder-like features of clips of the given lengths, each padded in time with its last frame as the
    pipeline pads them: noisy walks (a different step and skeleton per clip) with contact runs on the feet.
    Returns (features (B, T, 22, 21), lengths (B, 22))."""
    generator = torch.Generator().manual_seed(seed)
    names = sorted(presets())
    clips, lengths = [], []
    for k, f in enumerate(frames):
        positions, _, _ = walking_clip(f + 1, step=0.01 + 0.01 * k)
        skeleton = torch.from_numpy(presets()[names[k % len(names)]].bone_lengths).float()
        positions = motion_restoration(positions + 0.02 * torch.randn(positions.shape, generator=generator), skeleton)
        positions[..., 1] -= positions[:, list(FOOT_JOINTS), 1].min() - 0.01  # feet back on the floor
        features = motion_features(positions, skeleton) + 0.02 * torch.randn(f, 22, 21, generator=generator)
        planted = torch.rand(f // 6 + 1, 4, generator=generator) > 0.4  # contact runs of 6 frames
        features[:, list(FOOT_JOINTS), CONTACT.start] = planted.repeat_interleave(6, 0)[:f].float()
        clips.append(features)
        lengths.append(skeleton)
    longest = max(frames)
    padded = torch.stack([torch.cat((c, c[-1:].expand(longest - len(c), -1, -1))) for c in clips])
    return padded, torch.stack(lengths)


@pytest.mark.parametrize("options", [RestorationOptions(), RestorationOptions(False, 0.5)], ids=["served", "half"])
def test_a_batch_restores_each_clip_exactly_as_it_does_alone(options):
    """The whole chain on a batch of clips of different lengths (padded, masked by their real frames) gives
    every clip what it gets alone: MRO, the floor shift and the pinned feet see real frames only. Bit for bit on
    one thread; with several, float32 sums may be split differently for a batch (measured 3.7e-9 m on 2 threads),
    so the bound is 1e-6 m, far below what padding reaching a clip would move it."""
    frames = [10, 23, 37, 60]
    features, lengths = decoded_batch(frames)
    together = restore(features, lengths, frames, options)
    assert together.shape == (4, 60, 22, 3)
    moved = 0
    for k, f in enumerate(frames):
        alone = restore(features[k : k + 1, :f], lengths[k : k + 1], [f], options)[0]
        torch.testing.assert_close(together[k, :f], alone, rtol=0, atol=1e-6, msg=f"clip {k}")
        bones = bone_vectors(alone).norm(dim=-1)[:, 1:]
        assert torch.allclose(bones, lengths[k, 1:].expand_as(bones), atol=1e-5)
        other = restore(
            features[k : k + 1, :f], lengths[k : k + 1], [f], RestorationOptions(not options.foot_pinning, 0.0)
        )
        moved += int(not torch.equal(alone, other[0]))
    assert moved == len(frames)  # the options are applied: other options give every clip other positions


def test_foot_pinning_in_a_batch_is_each_clip_pinned_alone():
    """pin_feet and its smoothing on a padded batch: a contact run may end at a clip's last real frame, where the
    padding must not count as planted and the smoothing reflects at that frame, not at the batch's end."""
    frames = [12, 30, 49]
    features, lengths = decoded_batch(frames, seed=3)
    features[0, 6:, list(FOOT_JOINTS), CONTACT.start] = 1.0  # planted to its end, and beyond (padding)
    positions = keep_floor_contact(motion_restoration(positions_from_features(features), lengths),
                                   positions_from_features(features), frames)  # fmt: skip
    together = pin_feet(positions, features, lengths, frames)
    path = positions[:, :, list(FOOT_JOINTS)].flatten(2)
    smoothed = smooth_in_time(path, PIN_SMOOTH_FRAMES, frames)
    for k, f in enumerate(frames):
        alone = pin_feet(positions[k : k + 1, :f], features[k : k + 1, :f], lengths[k : k + 1])[0]
        torch.testing.assert_close(together[k, :f], alone, rtol=0, atol=1e-6, msg=f"clip {k}")
        assert torch.equal(smoothed[k, :f], smooth_in_time(path[k : k + 1, :f], PIN_SMOOTH_FRAMES)[0]), k
    assert all(not torch.equal(together[k, :f], positions[k, :f]) for k, f in enumerate(frames))  # feet pinned


def test_options_from_the_bundle_and_their_defaults():
    """bundle.json "restoration" sets any subset of the options (absent: today's served restoration, which the
    shipped bundle uses, so its model id stays); a misspelt field or an unknown bone is refused."""
    served = RestorationOptions()
    assert served.foot_pinning and set(served.rotation_weight) == set(ROTATION_DIRECTION_BONES)
    assert torch.equal(served.bone_weights(), torch.tensor([float(n in ROTATION_DIRECTION_BONES) for n in JOINT_NAMES]))
    shipped = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    assert "restoration" not in shipped
    assert bundle_restoration(SimpleNamespace(manifest=shipped, model_id=shipped["model_id"])) == served

    def from_manifest(section):
        return bundle_restoration(SimpleNamespace(manifest={"restoration": section}, model_id="m"))

    assert from_manifest({"foot_pinning": False}) == RestorationOptions(foot_pinning=False)
    assert torch.equal(from_manifest({"rotation_weight": 0.25}).bone_weights(), torch.full((22,), 0.25))
    assert from_manifest({"rotation_weight": {"neck": 1}}).bone_weights()[JOINT_NAMES.index("neck")] == 1.0
    refused = [
        ({"foot_pining": False}, "foot_pining"),
        ({"rotation_weight": {"elbow": 1}}, "unknown bones: elbow"),
        ({"rotation_weight": 2.0}, r"\[0, 1\]"),
        ({"foot_pinning": "no"}, "true or false"),
    ]
    for bad, message in refused:
        with pytest.raises(BundleError, match=message):
            from_manifest(bad)
    with pytest.raises(ValueError, match="JSON object"):
        restoration_from_dict([1, 2])
