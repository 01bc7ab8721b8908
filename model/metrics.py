"""Motion metrics (paper §4 and Table 1) with the exact formulas this project uses.

The paper defers its formulas to a supplement that is not available, so each function states its own.
Notation: p_tj ∈ R³ is joint j at frame t (metres, Y up, floor at y = 0), j = 0 is the pelvis (root),
parent(j) is the canonical tree's parent, fps is the frame rate (20 for this project's motions).

Physical metrics take torch positions (..., T, 22, 3) and return one value per sequence, shape (...); an
optional mask (..., T) marks valid (unpadded) frames, and a term counts only when every frame it uses is
valid (a sequence with no valid term gives NaN). Average over sequences yourself.

Distribution metrics take evaluator embeddings (numpy or CPU torch, (N, D)) and follow MoMask's
evaluation protocol (method-notes §1.5): FID, diversity, multimodality, R-precision and matching score in
batches of 32, and the 20-repeat mean ± 1.96·σ/√n.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
import torch

from .skeleton import FOOT_JOINTS, PARENTS

FPS = 20
SKATING_HEIGHT_M = 0.05  # a foot joint lower than this is on the ground
SKATING_SPEED_M_S = 0.5  # horizontal speed above which a grounded foot joint slides (2.5 cm/frame at 20 fps)


def _masked_mean(values: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """Mean over the last dim of values (..., K), counting only valid (..., K) entries."""
    if valid is None:
        return values.mean(dim=-1)
    valid = valid.to(values.dtype)
    return (values * valid).sum(dim=-1) / valid.sum(dim=-1)


def _window_mask(mask: torch.Tensor | None, width: int) -> torch.Tensor | None:
    """(..., T − width + 1): True where frames t .. t + width − 1 are all valid."""
    if mask is None:
        return None
    frames = mask.shape[-1] - width + 1
    out = mask[..., :frames].clone()
    for k in range(1, width):
        out &= mask[..., k : k + frames]
    return out


def mpjpe(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Root-aligned mean per-joint position error (metres), per sequence:

        MPJPE = 1/(T·22) Σ_t Σ_j ‖(p̂_tj − p̂_t0) − (p_tj − p_t0)‖₂

    The pelvis is subtracted in every frame, so global translation does not count; the root joint itself
    is in the mean with error 0 (MoMask's convention)."""
    error = ((pred - pred[..., :1, :]) - (target - target[..., :1, :])).norm(dim=-1)  # (..., T, 22)
    return _masked_mean(error.mean(dim=-1), mask)


def skeleton_error_mm(positions: torch.Tensor, lengths: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Bone-length error in millimetres, per sequence, against the target skeleton's lengths L (..., 22):

    SkelErr = 1000 · 1/(T·21) Σ_t Σ_{j=1..21} | ‖p_tj − p_t,parent(j)‖₂ − L_j |"""
    bones = positions[..., 1:, :] - positions[..., list(PARENTS[1:]), :]  # (..., T, 21, 3)
    error = (bones.norm(dim=-1) - lengths[..., None, 1:].to(positions.dtype)).abs()  # (..., T, 21)
    return 1000.0 * _masked_mean(error.mean(dim=-1), mask)


def jitter(positions: torch.Tensor, fps: float = FPS, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean jerk magnitude (m/s³), per sequence: the third finite difference of positions times fps³,

        Jitter = 1/((T−3)·22) Σ_{t=0..T−4} Σ_j ‖p_{t+3,j} − 3 p_{t+2,j} + 3 p_{t+1,j} − p_tj‖₂ · fps³

    Zero for any motion whose joints move with constant acceleration; needs T ≥ 4."""
    # (p₃ − p₀) − 3 (p₂ − p₁): the same sum, exactly zero for still frames
    third = (positions[..., 3:, :, :] - positions[..., :-3, :, :]) - 3 * (
        positions[..., 2:-1, :, :] - positions[..., 1:-2, :, :]
    )  # (..., T−3, 22, 3)
    return _masked_mean(third.norm(dim=-1).mean(dim=-1), _window_mask(mask, 4)) * fps**3


def jitter_error(
    pred: torch.Tensor, target: torch.Tensor, fps: float = FPS, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Jitter error (Table 1), m/s³ per sequence: |Jitter(pred) − Jitter(target)|, with `jitter` above; the
    reported number is its mean over sequences. Smooth restoration keeps the ground truth's jerk level,
    rotation-based restoration adds jerk."""
    return (jitter(pred, fps, mask) - jitter(target, fps, mask)).abs()


def foot_steps(
    positions: torch.Tensor,
    fps: float = FPS,
    height: float = SKATING_HEIGHT_M,
    speed: float = SKATING_SPEED_M_S,
    feet: tuple[int, ...] = FOOT_JOINTS,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The foot joints' frame steps t → t+1, by the skating metric's thresholds: grounded (..., T−1, F), True
    where the joint is lower than `height` in both frames; sliding (..., T−1, F), True where its horizontal
    speed exceeds `speed`; and the horizontal step (..., T−1, F, 2) in metres (x, z)."""
    feet_pos = positions[..., list(feet), :]  # (..., T, F, 3)
    low = feet_pos[..., 1] < height  # (..., T, F)
    grounded = low[..., 1:, :] & low[..., :-1, :]  # (..., T−1, F)
    step = (feet_pos[..., 1:, :, :] - feet_pos[..., :-1, :, :])[..., [0, 2]]  # (..., T−1, F, 2)
    return grounded, step.norm(dim=-1) * fps > speed, step


def foot_skating_ratio(
    positions: torch.Tensor,
    fps: float = FPS,
    mask: torch.Tensor | None = None,
    height: float = SKATING_HEIGHT_M,
    speed: float = SKATING_SPEED_M_S,
    feet: tuple[int, ...] = FOOT_JOINTS,
) -> torch.Tensor:
    """Fraction of frame steps t → t+1 (t = 0..T−2) in which a foot joint skates, per sequence:

        skate_t = ∃ j ∈ feet: y_tj < h  ∧  y_{t+1,j} < h  ∧  ‖xz_{t+1,j} − xz_tj‖₂ · fps > v
        SkateRatio = 1/(T−1) Σ_t skate_t

    feet: ankles and toes (left_ankle, left_foot, right_ankle, right_foot), heights above the floor y = 0;
    h = 5 cm and v = 0.5 m/s (HumanML3D-style: 2.5 cm per frame at 20 fps). A joint is grounded only if it
    is low in both frames, so lifting off while moving does not count."""
    grounded, sliding, _ = foot_steps(positions, fps, height, speed, feet)
    skate = (grounded & sliding).any(dim=-1).to(positions.dtype)  # (..., T−1)
    return _masked_mean(skate, _window_mask(mask, 2))


STANCE_SPEED_M_S = SKATING_SPEED_M_S  # a foot whose lowest joint moves slower than this is in stance
FLOOR_TOLERANCE_M = 0.01  # issue 23's feet bars: within 1 cm of the floor in stance, at most 1 cm below it
SIDES = ((FOOT_JOINTS[0], FOOT_JOINTS[1]), (FOOT_JOINTS[2], FOOT_JOINTS[3]))  # (ankle, toe) of the left, right foot


def lowest_foot_joints(positions: torch.Tensor, fps: float = FPS) -> tuple[torch.Tensor, torch.Tensor]:
    """Per foot (SIDES: its ankle and toe) and frame step t → t+1, the foot's lowest joint ℓ_t (the lower of the
    two at t): its height y(ℓ_t) and its horizontal speed from t to t+1, each (..., T−1, 2) for positions
    (..., T, 22, 3). What `floor_contact` measures stance by, and the served restoration too."""
    pair = positions[..., [j for side in SIDES for j in side], :].unflatten(-2, (2, 2))  # (..., T, foot, joint, 3)
    lowest = pair[..., 1].argmin(dim=-1, keepdim=True)  # (..., T, 2, 1) which joint of each foot is lower
    low = pair.gather(-2, lowest[..., None].expand(*lowest.shape, 3))[..., 0, :]  # (..., T, 2, 3) ℓ_t
    low_next = pair[..., 1:, :, :, :].gather(-2, lowest[..., :-1, :, :, None].expand(*lowest.shape[:-3], -1, 2, 1, 3))
    speed = (low_next[..., 0, :] - low[..., :-1, :, :])[..., [0, 2]].norm(dim=-1) * fps  # (..., T−1, 2)
    return low[..., :-1, :, 1], speed


def floor_contact(
    positions: torch.Tensor, fps: float = FPS, mask: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """How the feet meet the floor (y = 0), per sequence: positions (..., T, 22, 3) → four (...,) tensors.

    Per foot (its ankle and toe) and frame step t → t+1, the foot's lowest joint ℓ_t is the lower of the two at
    t (`lowest_foot_joints`); the foot is in **stance** when ℓ_t moves slower than STANCE_SPEED_M_S horizontally,
    and **planted** when it is in stance and lower than SKATING_HEIGHT_M (the skating metric's grounded joint
    that does not slide).

        stance_height_p95   95th percentile of |y(ℓ_t)| over the stance steps of both feet (m; NaN: no stance)
        stance_on_floor     share of those steps with |y(ℓ_t)| ≤ FLOOR_TOLERANCE_M
        below_floor         the deepest any foot joint goes under the floor, max(0, −min y) (m)
        planted_share       the less planted foot's share of planted steps (a gliding run scores 0)
    """
    feet = positions[..., list(FOOT_JOINTS), :]  # (..., T, 4, 3)
    valid = torch.ones(positions.shape[:-2], dtype=torch.bool, device=positions.device) if mask is None else mask.bool()
    steps = valid[..., 1:] & valid[..., :-1]  # (..., T−1)
    height, speed = lowest_foot_joints(positions, fps)  # (..., T−1, 2)
    stance = (speed < STANCE_SPEED_M_S) & steps[..., None]
    planted_shares = (stance & (height < SKATING_HEIGHT_M)).sum(-2) / steps.sum(-1, keepdim=True).clamp_min(1)
    heights, in_stance = height.abs().flatten(-2), stance.flatten(-2)  # (..., 2(T−1))
    masked = heights.masked_fill(~in_stance, torch.nan)
    count = in_stance.sum(-1)
    on_floor = ((heights <= FLOOR_TOLERANCE_M) & in_stance).sum(-1) / count.clamp_min(1)
    depth = feet[..., 1].masked_fill(~valid[..., None], torch.inf).amin(dim=(-2, -1))
    return {
        "stance_height_p95": torch.nanquantile(masked, 0.95, dim=-1),
        "stance_on_floor": torch.where(count > 0, on_floor, torch.nan),
        "below_floor": (-depth).clamp_min(0),
        "planted_share": planted_shares.amin(dim=-1),
    }


# ---- distribution metrics on evaluator embeddings ----


def _array(x: np.ndarray | torch.Tensor) -> np.ndarray:
    return np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64)


def fid(real: np.ndarray | torch.Tensor, generated: np.ndarray | torch.Tensor, eps: float = 1e-6) -> float:
    """Fréchet distance between Gaussians fitted to two embedding sets (N, D):

        FID = ‖μ_r − μ_g‖² + Tr(Σ_r + Σ_g − 2 (Σ_r Σ_g)^{1/2})

    Σ is the unbiased sample covariance; the matrix square root is scipy's (accurate for singular
    covariances too, so its singularity warning is silenced). If it is not finite, eps·I is added to both
    covariances and it is taken again; a residual imaginary part from round-off is dropped."""
    real, generated = _array(real), _array(generated)
    mu_r, mu_g = real.mean(axis=0), generated.mean(axis=0)
    cov_r, cov_g = np.atleast_2d(np.cov(real, rowvar=False)), np.atleast_2d(np.cov(generated, rowvar=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        root = scipy.linalg.sqrtm(cov_r @ cov_g)
    if not np.isfinite(root).all():
        offset = eps * np.eye(len(cov_r))
        root = scipy.linalg.sqrtm((cov_r + offset) @ (cov_g + offset))
    diff = mu_r - mu_g
    return float(diff @ diff + np.trace(cov_r) + np.trace(cov_g) - 2.0 * np.trace(root.real))


def diversity(embeddings: np.ndarray | torch.Tensor, num_pairs: int = 300, seed: int = 0) -> float:
    """Mean L2 distance over random pairs (MoMask: 300): two index lists of num_pairs, each drawn without
    replacement from the N embeddings (N, D) with a seeded generator,

        Div = 1/S Σ_s ‖e_{a_s} − e_{b_s}‖₂"""
    embeddings = _array(embeddings)
    if len(embeddings) < num_pairs:
        raise ValueError(f"diversity needs at least num_pairs={num_pairs} embeddings, got {len(embeddings)}")
    rng = np.random.default_rng(seed)
    first = rng.choice(len(embeddings), num_pairs, replace=False)
    second = rng.choice(len(embeddings), num_pairs, replace=False)
    return float(np.linalg.norm(embeddings[first] - embeddings[second], axis=-1).mean())


def multimodality(embeddings: np.ndarray | torch.Tensor, num_pairs: int = 10, seed: int = 0) -> float:
    """Mean L2 distance between generations for the same text (MoMask: 30 per text, 10 pairs): for each
    text i of (N, R, D), two index lists of num_pairs drawn without replacement from its R generations,

        MModality = 1/(N·S) Σ_i Σ_s ‖e_{i,a_is} − e_{i,b_is}‖₂"""
    embeddings = _array(embeddings)
    texts, repeats = embeddings.shape[:2]
    if repeats < num_pairs:
        raise ValueError(f"multimodality needs at least num_pairs={num_pairs} generations per text, got {repeats}")
    rng = np.random.default_rng(seed)
    first = np.argsort(rng.random((texts, repeats)), axis=1)[:, :num_pairs]  # (N, S) without replacement
    second = np.argsort(rng.random((texts, repeats)), axis=1)[:, :num_pairs]
    rows = np.arange(texts)[:, None]
    return float(np.linalg.norm(embeddings[rows, first] - embeddings[rows, second], axis=-1).mean())


def _batch_distances(text: np.ndarray, motion: np.ndarray, batch_size: int) -> list[np.ndarray]:
    """Euclidean text × motion distance matrices (batch, batch) of consecutive full batches (drop_last)."""
    if len(text) != len(motion):
        raise ValueError(f"{len(text)} text embeddings but {len(motion)} motion embeddings")
    if len(text) < batch_size:
        raise ValueError(f"need at least one full batch of {batch_size} pairs, got {len(text)}")
    out = []
    for start in range(0, len(text) - batch_size + 1, batch_size):
        t, m = text[start : start + batch_size], motion[start : start + batch_size]
        out.append(np.linalg.norm(t[:, None, :] - m[None, :, :], axis=-1))
    return out


def r_precision(
    text: np.ndarray | torch.Tensor, motion: np.ndarray | torch.Tensor, top_k: int = 3, batch_size: int = 32
) -> np.ndarray:
    """R-precision top-1..top_k, (top_k,): pairs (text_i, motion_i) are cut into consecutive batches of 32
    (a last partial batch is dropped); within a batch, text i hits at k when its own motion is among the k
    nearest motions by Euclidean distance,

        rank_i = #{m ≠ i in the batch : d(t_i, m) < d(t_i, m_i)},   R@k = mean_i [rank_i < k]

    (ties count in the pair's favour). Shuffle the pairs first, as MoMask's loader does."""
    ranks = np.concatenate(
        [(d < np.diag(d)[:, None]).sum(axis=1) for d in _batch_distances(_array(text), _array(motion), batch_size)]
    )
    return np.array([(ranks < k).mean() for k in range(1, top_k + 1)])


def matching_score(text: np.ndarray | torch.Tensor, motion: np.ndarray | torch.Tensor, batch_size: int = 32) -> float:
    """Matching score (multimodal distance): mean ‖t_i − m_i‖₂ over the pairs R-precision uses."""
    return float(
        np.concatenate([np.diag(d) for d in _batch_distances(_array(text), _array(motion), batch_size)]).mean()
    )


def mean_and_interval(values: np.ndarray | list[float]) -> tuple[float, float]:
    """Mean and 95 % half-width over evaluation repeats (MoMask: 20): (mean, 1.96 · std / √n), std with
    ddof = 0."""
    values = np.asarray(values, dtype=np.float64)
    return float(values.mean()), float(1.96 * values.std() / np.sqrt(len(values)))
