"""The quality bars (issue 7; issue 26 for timelines; issue 23 for the feet): pass or fail against thresholds set from the real rows, from
MRO's exact bones or by the issue.

Each bar is {"bar", "value", "threshold", "unit", "pass"}; the report lists them last and the markdown shows
them as a table."""

from __future__ import annotations

import math
from typing import Any

from .rows import AFTER_MRO

# Issue 26's bars (model/eval/timeline.py measures them).
POP_RATIO_BAR = 1.5  # a joint's largest speed in a transition / its 99th percentile in the segments
RECOGNITION_BAR = 0.05  # action accuracy in the timeline ≥ alone − this
LOOP_GAP_BAR_M = 0.02  # per-joint gap between the last and the first frame after root alignment
SEAM_RATIO_BAR = 1.0  # seam velocity jump / 99th percentile of the clip's velocity changes
TRAVEL_BAR_M = 0.01  # an in-place root's horizontal travel
BONE_BAR_M = 1e-6  # MRO's exact bones: issue 7's bar on the skeleton error (mean over frames and bones)
# Issue 23's feet bars (model/eval/feet.py measures them).
FLOOR_BAR_M = 0.01  # stance height above or below the floor, and the deepest a foot joint may go under it
PLANTED_SHARE_BAR = 0.25  # in a run, the share of the time the less planted foot is planted
# Issue 23 §2's bars (model/eval/sources.py measures them).
ACTION_ACCURACY_BAR = 0.7  # a new action's accuracy from its captions and from paraphrases, presets and random
BASELINE_LOSS_BAR = 0.05  # a current action may lose at most this much accuracy against the baseline bundle
SKATING_BAR = (
    0.090  # issues 7 and 23: over a split (t2m_bars), a source (sources_bars), a sample of every action (feet)
)
JITTER_BAR = 1.2  # × the real clips' jitter (issue 7's, as in t2m_bars)


def bar(name: str, value: float, threshold: float, passed: bool, unit: str = "") -> dict[str, Any]:
    return {"bar": name, "value": value, "threshold": threshold, "unit": unit, "pass": bool(passed)}


def t2m_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 7's quality bars, from the means: R-precision top-3 ≥ 90 % of real; FID ≤ 3× real test vs train;
    skating ≤ real + 0.02 and ≤ 0.090; jitter ≤ 1.2× real; skeleton error ≤ 1e-6 m; text control ≥ 80 %."""
    bars = []
    for setting, rows in report["settings"].items():
        (_, real), (_, gen) = rows.items()
        m = {k: v["mean"] for k, v in gen.items()}
        r = {k: v["mean"] for k, v in real.items()}
        bars += [
            bar(f"R-precision top-3 ≥ 0.9 × real ({setting})", m["top3"], 0.9 * r["top3"], m["top3"] >= 0.9 * r["top3"]),
            bar(f"FID ≤ 3 × real FID vs train ({setting})", m["fid"], 3 * r["fid"], m["fid"] <= 3 * r["fid"]),
            bar(f"skating ratio ≤ min(real + 0.02, {SKATING_BAR:.3f}) ({setting})", m["skating_ratio"],
                min(r["skating_ratio"] + 0.02, SKATING_BAR), m["skating_ratio"] <= min(r["skating_ratio"] + 0.02, SKATING_BAR)),
            bar(f"jitter ≤ 1.2 × real ({setting})", m["jitter"], 1.2 * r["jitter"], m["jitter"] <= 1.2 * r["jitter"],
                "m/s³"),
            bar(f"skeleton error ≤ 1e-6 m ({setting})", m["skeleton_error_mm"], 1e-3, m["skeleton_error_mm"] <= 1e-3,
                "mm"),
        ]  # fmt: skip
    for name, row in report.get("text_control", {}).get("per_skeleton", {}).items():
        bars.append(bar(f"text control accuracy ≥ 0.8 ({name})", row["accuracy"], 0.8, row["accuracy"] >= 0.8))
        bars.append(bar(f"skeleton error ≤ 1e-6 m (text control, {name})", row["skeleton_error_mm"], 1e-3,
                        row["skeleton_error_mm"] <= 1e-3, "mm"))  # fmt: skip
    return bars


def vae_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 7: skeleton error after MRO ≤ 1e-6 m on every skeleton, for every checkpoint."""
    bars = []
    for setting, rows in report["settings"].items():
        for key, row in rows.items():
            if key.endswith(AFTER_MRO):
                value = row["skeleton_error_mm"]["mean"]
                bars.append(bar(f"skeleton error after MRO ({key}, {setting})", value, 1e-3, value <= 1e-3, "mm"))
    return bars


def timeline_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 26's bars, on the worst seed of each timeline case (the pops: the worst transition) and on the pooled
    segment recognition."""
    bars = []
    for name, c in report["cases"].items():
        if c["pop_ratio_max"] is not None:
            bars.append(bar(f"joint speed in a transition ≤ {POP_RATIO_BAR} × its segments' 99th percentile ({name})",
                            c["pop_ratio_max"], POP_RATIO_BAR, c["pop_ratio_max"] <= POP_RATIO_BAR, "×"))  # fmt: skip
        bars.append(bar(f"skeleton error ≤ 1e-6 m ({name})", c["skeleton_error_mm_max"], 1000 * BONE_BAR_M,
                        c["skeleton_error_mm_max"] <= 1000 * BONE_BAR_M, "mm"))  # fmt: skip
        if "loop_gap_m_max" in c:
            bars.append(bar(f"loop gap after root alignment ≤ 2 cm ({name})", 100 * c["loop_gap_m_max"],
                            100 * LOOP_GAP_BAR_M, c["loop_gap_m_max"] <= LOOP_GAP_BAR_M, "cm"))  # fmt: skip
            bars.append(bar(f"seam velocity jump ≤ the clip's 99th percentile ({name})", c["seam_ratio_max"],
                            SEAM_RATIO_BAR, c["seam_ratio_max"] <= SEAM_RATIO_BAR, "×"))  # fmt: skip
        if "travel_m_max" in c:
            bars.append(bar(f"in-place root travel ≤ 1 cm ({name})", 100 * c["travel_m_max"], 100 * TRAVEL_BAR_M,
                            c["travel_m_max"] <= TRAVEL_BAR_M, "cm"))  # fmt: skip
            bars.append(bar(f"in-place skating ≤ world clip's ({name})", c["skating_ratio"], c["world_skating_ratio"],
                            c["skating_ratio"] <= c["world_skating_ratio"]))  # fmt: skip
    if "recognition" in report:
        r = report["recognition"]
        bars.append(bar(f"segment action accuracy ≥ alone − {RECOGNITION_BAR}", r["timeline"],
                        r["alone"] - RECOGNITION_BAR, r["difference"] >= -RECOGNITION_BAR))  # fmt: skip
    if "recognition_own_frames" in report:
        r = report["recognition_own_frames"]
        bars.append(bar(f"segment action accuracy on its own frames (no transition) ≥ alone − {RECOGNITION_BAR}",
                        r["timeline"], r["alone"] - RECOGNITION_BAR, r["difference"] >= -RECOGNITION_BAR))  # fmt: skip
    return bars


def feet_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 23's feet bars on each action's generated clips: stance height p95 ≤ 1 cm (mean over clips); no foot
    joint more than 1 cm under the floor (worst clip); in a run, the less planted foot planted ≥ 25 % of the
    time (mean); exact bones (skeleton error ≤ 1e-6 m, worst). Issue 23's skating bar (≤ 0.090) is over a whole
    split (`omniskel eval t2m`): walks and runs alone skate more, the real ones too (the report shows both); with
    the broad caption sample ("captions"), it and the jitter bar apply to that sample's mean."""
    bars = []
    for action, a in report["actions"].items():
        g = a["generated"]
        stance = g["stance_height_p95"]["mean"] if g["stance_height_p95"] else math.inf
        bars += [
            bar(f"stance height p95 ≤ 1 cm ({action}, mean)", 100 * stance, 100 * FLOOR_BAR_M, stance <= FLOOR_BAR_M,
                "cm"),
            bar(f"no foot joint > 1 cm under the floor ({action}, worst)", 100 * g["below_floor"]["worst"],
                100 * FLOOR_BAR_M, g["below_floor"]["worst"] <= FLOOR_BAR_M, "cm"),
            bar(f"skeleton error ≤ 1e-6 m ({action}, worst)", g["skeleton_error_mm"]["worst"], 1000 * BONE_BAR_M,
                g["skeleton_error_mm"]["worst"] <= 1000 * BONE_BAR_M, "mm"),
        ]  # fmt: skip
        if action == "run":
            share = g["planted_share"]["mean"]
            bars.append(bar(f"each foot planted ≥ {PLANTED_SHARE_BAR:.0%} of the time ({action}, mean)", share,
                            PLANTED_SHARE_BAR, share >= PLANTED_SHARE_BAR))  # fmt: skip
    if "captions" in report:
        g, r = report["captions"]["generated"], report["captions"]["real"]
        skating, jitter, real_jitter = g["skating_ratio"]["mean"], g["jitter"]["mean"], r["jitter"]["mean"]
        bars += [
            bar(f"skating ratio ≤ {SKATING_BAR} (all actions, mean)", skating, SKATING_BAR, skating <= SKATING_BAR),
            bar(f"jitter ≤ {JITTER_BAR} × real (all actions, mean)", jitter, JITTER_BAR * real_jitter,
                jitter <= JITTER_BAR * real_jitter, "m/s³"),
        ]  # fmt: skip
    return bars


def sources_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 23 §2's bars: a new action (known to the evaluator) reaches ACTION_ACCURACY_BAR in every generated
    condition; a base-corpus action with a baseline loses at most BASELINE_LOSS_BAR in any; a source's bones stay
    exact and its skating under SKATING_BAR in every condition. Each bar shows the worst condition."""
    bars, conditions = [], report["conditions"]
    for source, rows in report["actions"].items():
        for action, row in rows.items():
            name = f"{source}/{action}" + (", train captions" if row["train_captions"] else "")
            if row["new"] and row["known_to_evaluator"]:
                worst = min(row["accuracy"][c] for c in conditions)
                bars.append(bar(f"action accuracy ≥ {ACTION_ACCURACY_BAR} in every condition ({name})", worst,
                                ACTION_ACCURACY_BAR, worst >= ACTION_ACCURACY_BAR))  # fmt: skip
            deltas = [v for c, v in row.get("baseline_delta", {}).items() if c in conditions]
            if deltas:
                bars.append(bar(f"accuracy loss against the baseline ≤ {BASELINE_LOSS_BAR} in every condition "
                                f"({name})", min(deltas), -BASELINE_LOSS_BAR, min(deltas) >= -BASELINE_LOSS_BAR))  # fmt: skip
    for source, measured in report["sources"].items():
        generated = [measured["rows"][c] for c in conditions]
        error, skating = max(r["skeleton_error_mm"] for r in generated), max(r["skating_ratio"] for r in generated)
        bars += [
            bar(f"skeleton error ≤ 1e-6 m in every condition ({source})", error, 1000 * BONE_BAR_M,
                error <= 1000 * BONE_BAR_M, "mm"),
            bar(f"skating ratio ≤ {SKATING_BAR:.3f} in every condition ({source})", skating, SKATING_BAR,
                skating <= SKATING_BAR),
        ]  # fmt: skip
    return bars
