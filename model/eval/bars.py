"""The quality bars (issue 7): pass or fail against thresholds set from the real rows or from MRO's exact bones.

Each bar is {"bar", "value", "threshold", "unit", "pass"}; the report lists them last and the markdown shows
them as a table."""

from __future__ import annotations

from typing import Any

from .rows import AFTER_MRO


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
            bar(f"skating ratio ≤ min(real + 0.02, 0.090) ({setting})", m["skating_ratio"],
                min(r["skating_ratio"] + 0.02, 0.090), m["skating_ratio"] <= min(r["skating_ratio"] + 0.02, 0.090)),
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
