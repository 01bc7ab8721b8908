"""Motion and distribution metrics on hand-made inputs with known answers."""

import numpy as np
import pytest
import torch

from omniskel.model import metrics
from omniskel.model.skeleton import FOOT_JOINTS, presets

FPS = metrics.FPS


def standing(frames: int = 40) -> torch.Tensor:
    """(T, 22, 3) the default skeleton's rest pose, feet on the floor, repeated."""
    rest = torch.tensor(presets()["default"].rest_positions())
    rest[:, 1] -= rest[:, 1].min()
    return rest.repeat(frames, 1, 1)


def test_mpjpe_ignores_global_translation_per_frame():
    motion = standing() + 0.01 * torch.randn(40, 22, 3, dtype=torch.float64)
    drift = torch.randn(40, 1, 3, dtype=torch.float64)  # a different translation in every frame
    assert metrics.mpjpe(motion + drift, motion) < 1e-12


def test_mpjpe_known_offsets():
    motion = standing()
    moved = motion.clone()
    moved[:, 20] += torch.tensor([0.0, 0.03, 0.04])  # left wrist off by 5 cm
    assert metrics.mpjpe(moved, motion) == pytest.approx(0.05 / 22)
    moved = motion.clone()
    moved[:, 0] += torch.tensor([0.1, 0.0, 0.0])  # root alone moved: every other joint is off by 10 cm relative to it
    assert metrics.mpjpe(moved, motion) == pytest.approx(0.1 * 21 / 22)


def test_mpjpe_batched_and_masked():
    motion = standing().repeat(2, 1, 1, 1)  # (2, T, 22, 3)
    moved = motion.clone()
    moved[0, :, 20, 2] += 0.22
    moved[1, 20:, 20, 2] += 0.22  # error only in frames the mask drops
    mask = torch.zeros(2, 40, dtype=torch.bool)
    mask[:, :20] = True
    assert torch.allclose(metrics.mpjpe(moved, motion, mask), torch.tensor([0.01, 0.0], dtype=torch.float64))
    assert torch.allclose(metrics.mpjpe(moved, motion), torch.tensor([0.01, 0.005], dtype=torch.float64))


def test_skeleton_error_in_millimetres():
    skeleton = presets()["default"]
    motion = standing()
    lengths = torch.tensor(skeleton.bone_lengths)
    assert metrics.skeleton_error_mm(motion, lengths) < 1e-9
    assert metrics.skeleton_error_mm(motion, lengths + 0.002) == pytest.approx(2.0)
    stretched = torch.tensor(presets()["default"].from_lengths(skeleton.bone_lengths * 1.1).rest_positions())
    expected = 1000 * 0.1 * skeleton.bone_lengths[1:].mean()
    assert metrics.skeleton_error_mm(stretched.repeat(5, 1, 1), lengths) == pytest.approx(expected)


def test_jitter_of_polynomials():
    t = torch.arange(30, dtype=torch.float64) / FPS  # seconds
    motion = standing(30)
    assert metrics.jitter(motion) == 0
    constant_acceleration = motion + (0.5 * 9.81 * t**2 + 1.3 * t)[:, None, None]
    assert metrics.jitter(constant_acceleration) < 1e-7
    cubic = motion.clone()
    cubic[..., 0] += 2.0 * t[:, None] ** 3  # x = 2 t³: jerk 12 m/s³ along x for every joint
    assert metrics.jitter(cubic) == pytest.approx(12.0)
    assert metrics.jitter(cubic[::2], fps=FPS / 2) == pytest.approx(12.0)  # fps enters as fps³
    assert metrics.jitter_error(cubic, motion) == pytest.approx(12.0)
    assert metrics.jitter_error(motion, cubic) == pytest.approx(12.0)


def test_jitter_counts_only_fully_valid_windows():
    motion = standing(10)
    motion[8:, :, 0] += 1.0  # a jump inside the padding
    mask = torch.arange(10) < 8
    assert metrics.jitter(motion, mask=mask) == 0
    assert metrics.jitter(motion) > 0


def sliding_feet(speed: float, height: float, frames: int = 21) -> torch.Tensor:
    """Standing pose moved so every foot joint sits at `height` and slides along +Z at `speed` m/s."""
    motion = standing(frames)
    motion[..., 1] += height - motion[:, list(FOOT_JOINTS), 1].min()
    motion[:, list(FOOT_JOINTS), 1] = height
    motion[..., 2] += speed * torch.arange(frames, dtype=torch.float64)[:, None] / FPS
    return motion


def test_foot_skating_ratio():
    assert metrics.foot_skating_ratio(sliding_feet(1.0, 0.0)) == 1.0  # 5 cm/frame on the floor
    assert metrics.foot_skating_ratio(sliding_feet(1.0, 0.08)) == 0.0  # same speed, in the air
    assert metrics.foot_skating_ratio(sliding_feet(0.3, 0.0)) == 0.0  # slower than 0.5 m/s: planted enough
    assert metrics.foot_skating_ratio(standing()) == 0.0
    bouncing = sliding_feet(0.0, 0.0)
    bouncing[1::2, list(FOOT_JOINTS), 1] = 0.04  # fast up and down below 5 cm: vertical motion is not skating
    assert metrics.foot_skating_ratio(bouncing) == 0.0


def test_foot_skating_counts_steps_and_lift_off():
    motion = sliding_feet(1.0, 0.0, frames=11)  # 10 steps, all sliding on the floor
    motion[6:, list(FOOT_JOINTS), 1] = 0.2  # feet leave the floor from frame 6: steps 5→6 .. 9→10 do not count
    assert metrics.foot_skating_ratio(motion) == pytest.approx(0.5)
    right_only = sliding_feet(1.0, 0.0, frames=11)
    right_only[:, [7, 10], 1] = 0.2  # left foot up: one foot is enough
    assert metrics.foot_skating_ratio(right_only) == 1.0
    mask = torch.arange(11) < 6
    assert metrics.foot_skating_ratio(motion, mask=mask) == 1.0


LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE = FOOT_JOINTS


def two_feet(frames: int = 21) -> torch.Tensor:
    """(T, 22, 3) float64: only the feet matter to floor_contact; both stand still, ankle 8 cm up, toe on the
    floor."""
    motion = torch.zeros(frames, 22, 3, dtype=torch.float64)
    motion[:, [LEFT_ANKLE, RIGHT_ANKLE], 1] = 0.08
    motion[:, [LEFT_ANKLE, LEFT_TOE], 0] = 0.1  # left foot at x = +10 cm, right at x = 0
    return motion


def contact(motion: torch.Tensor, mask: torch.Tensor | None = None) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.floor_contact(motion, mask=mask).items()}


def test_floor_contact_of_feet_standing_still_on_the_floor():
    assert contact(two_feet()) == {"stance_height_p95": 0.0, "stance_on_floor": 1.0, "below_floor": 0.0,
                                   "planted_share": 1.0}  # fmt: skip
    raised = two_feet()
    raised[:, list(FOOT_JOINTS), 1] += 0.03  # standing still 3 cm above the floor: stance, planted, not on it
    c = contact(raised)
    assert c["stance_height_p95"] == pytest.approx(0.03) and c["stance_on_floor"] == 0.0
    assert c["planted_share"] == 1.0 and c["below_floor"] == 0.0
    heel = two_feet()
    heel[:, [LEFT_ANKLE, RIGHT_ANKLE], 1] = 0.005  # heels down, toes 4 cm up: the lowest joint is the ankle
    heel[:, [LEFT_TOE, RIGHT_TOE], 1] = 0.04
    assert contact(heel)["stance_height_p95"] == pytest.approx(0.005) and contact(heel)["stance_on_floor"] == 1.0


def test_floor_contact_of_a_gliding_foot():
    """A foot sliding at 1 m/s on the floor is never in stance nor planted: the less planted foot's share is 0;
    both gliding leave no stance at all (NaN height and share on the floor)."""
    frames = 21
    glide = two_feet(frames)
    glide[:, [LEFT_ANKLE, LEFT_TOE], 2] += 1.0 * torch.arange(frames, dtype=torch.float64)[:, None] / FPS
    c = contact(glide)
    assert c["planted_share"] == 0.0
    assert c["stance_height_p95"] == 0.0 and c["stance_on_floor"] == 1.0  # the right foot's stance only
    slow = two_feet(frames)  # 0.3 m/s: slower than STANCE_SPEED_M_S, so the foot is planted
    slow[:, list(FOOT_JOINTS), 2] += 0.3 * torch.arange(frames, dtype=torch.float64)[:, None] / FPS
    assert contact(slow)["planted_share"] == 1.0
    both = two_feet(frames)
    both[:, list(FOOT_JOINTS), 2] += 1.0 * torch.arange(frames, dtype=torch.float64)[:, None] / FPS
    c = contact(both)
    assert np.isnan(c["stance_height_p95"]) and np.isnan(c["stance_on_floor"]) and c["planted_share"] == 0.0
    half = two_feet(frames)  # the left foot glides in the second half of the steps only
    half[11:, [LEFT_ANKLE, LEFT_TOE], 2] += 0.05 * torch.arange(1, frames - 10, dtype=torch.float64)[:, None]
    assert contact(half)["planted_share"] == pytest.approx(0.5)


def test_floor_contact_of_a_foot_under_the_floor():
    """The deepest foot joint counts, in any frame, in stance or not; a stance height is |y|, so a toe 2 cm
    under the floor is as far from it as one 2 cm above."""
    under = two_feet()
    under[:, LEFT_TOE, 1] = -0.02
    under[7, RIGHT_ANKLE, 1] = -0.035  # one frame, the right ankle (not its foot's lowest joint otherwise)
    c = contact(under)
    assert c["below_floor"] == pytest.approx(0.035)
    assert c["stance_height_p95"] == pytest.approx(0.02) and c["stance_on_floor"] == pytest.approx(
        19 / 40
    )  # the ankle's frame too


def test_floor_contact_counts_only_masked_in_frames():
    """Frames outside the mask count for nothing: a dip under the floor, a glide and a batch row's padding."""
    frames = 21
    motion = two_feet(frames).repeat(2, 1, 1, 1)  # (2, T, 22, 3)
    motion[0, 15:, LEFT_TOE, 1] = -0.1  # under the floor in the masked-out frames
    motion[1, 15:, [LEFT_ANKLE, LEFT_TOE], 2] += 0.05 * torch.arange(1, frames - 14, dtype=torch.float64)[:, None]
    mask = torch.arange(frames) < 15
    masked = metrics.floor_contact(motion, mask=mask.expand(2, -1))
    assert masked["below_floor"].tolist() == [0.0, 0.0]
    assert masked["planted_share"].tolist() == [1.0, 1.0] and masked["stance_on_floor"].tolist() == [1.0, 1.0]
    unmasked = metrics.floor_contact(motion)
    assert unmasked["below_floor"][0] == pytest.approx(0.1) and unmasked["planted_share"][1] == pytest.approx(0.7)


def test_fid_identical_and_shifted_gaussians():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4000, 8))
    assert abs(metrics.fid(x, x)) < 1e-6
    shift = np.array([1.0, -2.0, 0.5, 0, 0, 0, 0, 3.0])
    assert metrics.fid(x, x + shift) == pytest.approx(shift @ shift, abs=1e-6)  # same covariance exactly
    y = rng.normal(size=(200000, 8))
    assert metrics.fid(x, y + shift) == pytest.approx(shift @ shift, abs=0.1)


def test_fid_known_covariances():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50000, 4))
    # Σ = I vs 4I: Tr(I + 4I − 2·2I) = D
    assert metrics.fid(x, 2.0 * rng.normal(size=(50000, 4))) == pytest.approx(4.0, abs=0.1)


def test_fid_singular_covariance_is_finite():
    rng = np.random.default_rng(2)
    x = np.zeros((100, 6))
    x[:, :2] = rng.normal(size=(100, 2))  # rank 2 of 6
    value = metrics.fid(x, x[::-1] + 1.0)
    assert np.isfinite(value) and value == pytest.approx(6.0, abs=1e-3)


def test_fid_retries_with_eps_when_the_square_root_fails(monkeypatch):
    calls = []
    real_sqrtm = metrics.scipy.linalg.sqrtm

    def flaky(matrix):
        calls.append(matrix)
        return np.full_like(matrix, np.nan) if len(calls) == 1 else real_sqrtm(matrix)

    monkeypatch.setattr(metrics.scipy.linalg, "sqrtm", flaky)
    x = np.random.default_rng(3).normal(size=(500, 3))
    assert metrics.fid(x, x + 1.0) == pytest.approx(3.0, abs=1e-4)
    assert len(calls) == 2 and np.allclose(calls[1] - calls[0], 1e-6 * (np.cov(x, rowvar=False) * 2), atol=1e-9)


def test_diversity():
    one_hot = np.eye(500)  # all distinct pairs are √2 apart
    value = metrics.diversity(one_hot, num_pairs=300, seed=3)
    assert 0.97 * np.sqrt(2) < value <= np.sqrt(2) + 1e-12
    assert metrics.diversity(np.ones((400, 5))) == 0.0
    x = np.random.default_rng(4).normal(size=(400, 16))
    assert metrics.diversity(x, seed=5) == metrics.diversity(x, seed=5)  # seeded
    assert metrics.diversity(3 * x, seed=5) == pytest.approx(3 * metrics.diversity(x, seed=5))
    with pytest.raises(ValueError, match="num_pairs"):
        metrics.diversity(x[:10])


def test_multimodality():
    same = np.repeat(np.random.default_rng(6).normal(size=(12, 1, 8)), 30, axis=1)  # (12, 30, 8)
    assert metrics.multimodality(same) == 0.0
    spread = np.broadcast_to(5.0 * np.eye(30), (12, 30, 30))  # generations 5√2 apart
    value = metrics.multimodality(spread, num_pairs=10, seed=7)
    assert 0.8 * 5 * np.sqrt(2) < value <= 5 * np.sqrt(2) + 1e-12
    with pytest.raises(ValueError, match="num_pairs"):
        metrics.multimodality(same[:, :5])


def test_r_precision_perfect_and_second_best():
    motion = np.random.default_rng(8).normal(size=(96, 16))
    assert metrics.r_precision(motion, motion).tolist() == [1.0, 1.0, 1.0]
    assert metrics.matching_score(motion, motion) == 0.0
    # motions 10·e_i; text i = 0.4 m_i + 0.6 m_next (next in its batch): the next motion is nearest
    # (0.4·10√2), its own second (0.6·10√2), every other one farther (√(4² + 6² + 10²))
    motion = 10.0 * np.eye(96)
    following = np.concatenate([np.roll(motion[b : b + 32], -1, axis=0) for b in range(0, 96, 32)])
    text = 0.4 * motion + 0.6 * following
    top = metrics.r_precision(text, motion, top_k=3)
    assert top[0] == 0.0 and top[1] == 1.0 and top[2] == 1.0


def test_r_precision_uses_batches_of_32_and_drops_the_rest():
    rng = np.random.default_rng(9)
    motion = rng.normal(size=(70, 4))  # 2 full batches; the last 6 pairs are dropped
    text = motion.copy()
    text[64:] = 100.0  # ruined pairs, but in the dropped remainder
    assert metrics.r_precision(text, motion).tolist() == [1.0, 1.0, 1.0]
    assert metrics.matching_score(text, motion) == 0.0
    text[0] = motion[1]  # text 0 now equals motion 1: a miss at top-1 for 1 of 64 pairs
    assert metrics.r_precision(text, motion)[0] == pytest.approx(63 / 64)
    with pytest.raises(ValueError, match="full batch"):
        metrics.r_precision(text[:20], motion[:20])


def test_matching_score_is_mean_pair_distance():
    motion = np.zeros((32, 3))
    text = np.zeros((32, 3))
    text[:, 0] = np.arange(32)
    assert metrics.matching_score(text, motion) == pytest.approx(np.arange(32).mean())


def test_mean_and_interval():
    mean, half = metrics.mean_and_interval([1.0, 3.0] * 10)
    assert mean == 2.0 and half == pytest.approx(1.96 * 1.0 / np.sqrt(20))
