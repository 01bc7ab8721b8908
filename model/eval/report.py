"""The report as files: <out>/eval_<kind>_<split>.json and a markdown rendering of it (one table per skeleton
setting, then the checks and the quality bars); and the JSON form of the served restoration's rotation weight,
which both reports record."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ..restoration import RestorationOptions
from ..skeleton import JOINT_NAMES
from .bars import POP_RATIO_BAR
from .judge import LABEL

LABEL_NOTE = (
    "Distribution metrics (FID, R-precision, matching score, diversity, multimodality) use the project "
    "evaluator (model/evaluator.py, trained on this corpus): comparable within this project, not with "
    "HumanML3D papers."
)
VAE_NOTE = (
    "The evaluator re-poses every motion onto the canonical rig keeping each bone's direction, so it does not "
    "see bone-length errors: MRO (which keeps the directions and the root) shares the position-based row's FID "
    "and R-precision, as in the paper's Table 1."
)
VAE_COLUMNS = [("fid", "FID↓", 3), ("top1", "Top 1↑", 3), ("top2", "Top 2↑", 3), ("top3", "Top 3↑", 3),
               ("style_accuracy", "Style↑", 3), ("mpjpe_mm", "MPJPE (mm)↓", 1),
               ("skeleton_error_mm", "Skeleton error (mm)↓", 4), ("jitter_error", "Jitter error (m/s³)↓", 2),
               ("skating_ratio", "Skating ratio↓", 3)]  # fmt: skip
T2M_COLUMNS = [("fid", "FID↓", 3), ("top1", "Top 1↑", 3), ("top2", "Top 2↑", 3), ("top3", "Top 3↑", 3),
               ("matching", "Matching↓", 3), ("style_accuracy", "Style↑", 3), ("diversity", "Diversity→", 3),
               ("multimodality", "MModality↑", 3), ("skeleton_error_mm", "Skeleton error (mm)↓", 4),
               ("jitter", "Jitter (m/s³)", 2), ("skating_ratio", "Skating ratio↓", 3)]  # fmt: skip
SETTING_TITLES = {
    "canonical": "Canonical default skeleton",
    "random": "Random skeletons (the split's skeleton table)",
}


def _cell(value: dict[str, float] | None, digits: int) -> str:
    if value is None or not math.isfinite(value["mean"]):
        return "—"
    return f"{value['mean']:.{digits}f} ± {value['ci95']:.{digits}f}"


def render_markdown(report: dict[str, Any]) -> str:
    """The report as markdown tables (one per skeleton setting, one per measure of a timeline report, one per
    action of a feet report), then the checks and the quality bars."""
    if report["kind"] == "timeline":
        return timeline_markdown(report)
    if report["kind"] == "feet":
        return feet_markdown(report)
    if report["kind"] == "sources":
        return sources_markdown(report)
    columns = VAE_COLUMNS if report["kind"] == "vae" else T2M_COLUMNS
    title = "SR-VAE cross-skeleton reconstruction (Table 1 analogue)" if report["kind"] == "vae" else (
        "Text-to-motion generation (Table 2 analogue)")  # fmt: skip
    p = report["protocol"]
    lines = [
        f"# {title}: split `{report['split']}`, {LABEL}",
        "",
        LABEL_NOTE + (" " + VAE_NOTE if report["kind"] == "vae" else ""),
        "",
        f"Protocol on {report['motions']} motions: {p['repeats']} repeats × {p['max_batches']} batches of {p['batch_size']}, mean ± 1.96σ/√n; "
        f"diversity over {p['diversity_pairs']} pairs"
        + (
            f"; multimodality {p['mm_samples']} generations × {p['mm_batches']} batches, {p['mm_pairs']} pairs"
            if report["kind"] == "t2m"
            else ""
        )
        + f". Evaluator's own test R-precision: {json.dumps(report['evaluator']['own_quality'].get('test', {}))}.",
    ]
    if "rotation_weight" in report:
        weight = report["rotation_weight"]
        share = ", ".join(f"{b} {w:g}" for b, w in weight.items()) if isinstance(weight, dict) else f"{weight:g}"
        lines.append(f"Served restoration (`restoration.restore`): share of rotation-based bone directions: {share or 'none'}"
                     " (other bones: MRO).")  # fmt: skip
    for setting, rows in report["settings"].items():
        lines += ["", f"## {SETTING_TITLES[setting]}", ""]
        lines.append("| Method | " + " | ".join(h for _, h, _ in columns) + " |")
        lines.append("|---|" + "---|" * len(columns))
        for name, row in rows.items():
            lines.append(f"| {name} | " + " | ".join(_cell(row.get(k), d) for k, _, d in columns) + " |")
    if "token_invariance" in report:
        t = report["token_invariance"]
        lines += ["", "## Token invariance (paper §4.1)", "",
                  f"Base-layer tokens of {t['motions']} motions re-posed on {', '.join(t['skeletons'])}: "
                  f"same motion agree {t['same_motion_agreement']:.3f}, different motions {t['other_motion_agreement']:.3f} "
                  f"(chance {t['chance']:.4f})."]  # fmt: skip
    for key, title in (("text_control", "durations from the length estimator, as served"),
                       ("text_control_fixed_duration", "every prompt at a fixed length")):  # fmt: skip
        if key in report:
            lines += text_control_markdown(report[key], title)
    lines += bars_markdown(report["bars"], "issue 7")
    return "\n".join(lines) + "\n"


def bars_markdown(bars: list[dict[str, Any]], issue: str) -> list[str]:
    lines = ["", f"## Quality bars ({issue})", "", "| Bar | Value | Threshold | Pass |", "|---|---|---|---|"]
    return lines + [f"| {b['bar']} | {b['value']:.4g} {b['unit']} | {b['threshold']:.4g} | "
                    f"{'yes' if b['pass'] else 'NO'} |" for b in bars]  # fmt: skip


def _figure(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    return "—" if value is None else f"{scale * value:.{digits}f}"


def _counts(labels: dict[str, int]) -> str:
    return ", ".join(f"{label} {n}" for label, n in labels.items())


def _pair(worst: float | None, mean: float | None) -> str:
    return "—" if worst is None or mean is None else f"{worst:.2f} ({mean:.2f})"


def timeline_markdown(report: dict[str, Any]) -> str:
    """A timeline report (model/eval/timeline.py): one row per case (worst seed; the pop ratios' means in
    brackets), the segment recognition, the bars."""
    lines = [
        f"# Timelines, loops and in-place clips (issue 26): {report['model_id']}, {LABEL}",
        "",
        f"{len(report['cases'])} cases from `{report['timelines']}` × {len(report['seeds'])} seeds; "
        f"a figure is the worst seed's unless marked mean.",
        "",
        f"| Case | Frames | Transitions | Pop ratio max (mean) | Over {POP_RATIO_BAR:g} | Control: alone max (mean) "
        "| Skeleton error (µm) | Bone error max (µm) | Loop gap (cm) | Seam ratio | Root travel (cm) "
        "| Skating in place / world (mean) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, c in report["cases"].items():
        frames = sorted({r["frames"] for r in c["per_seed"]})
        pops = [
            _pair(c["pop_ratio_max"], c["pop_ratio_mean"]),
            _figure(c["pops_over_bar"]),
            _pair(c["control_pop_ratio_max"], c["control_pop_ratio_mean"]),
        ]
        skating = f"{c['skating_ratio']:.3f} / {c['world_skating_ratio']:.3f}" if "skating_ratio" in c else "—"
        lines.append(
            f"| {name} | {', '.join(map(str, frames))} | {c['transitions']} | {' | '.join(pops)} | "
            f"{_figure(c['skeleton_error_mm_max'], 1000, 3)} | {_figure(c['bone_error_m_max'], 1e6, 2)} | "
            f"{_figure(c.get('loop_gap_m_max'), 100)} | {_figure(c.get('seam_ratio_max'))} | "
            f"{_figure(c.get('travel_m_max'), 100, 3)} | {skating} |"
        )
    if "recognition" in report:
        r = report["recognition"]
        lines += ["", f"## Segment recognition (content head of the {LABEL})", "",
                  f"{r['segments']} segments: action accuracy {r['timeline']:.3f} cut out of their timelines, "
                  f"{r['alone']:.3f} as the same prompts alone (difference {r['difference']:+.3f}).", "",
                  "| Action | In the timeline | Alone | Classified as: in the timeline / alone |",
                  "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {a} | {v['timeline']:.2f} | {v['alone']:.2f} | {_counts(v['timeline_classified_as'])} / "
                  f"{_counts(v['alone_classified_as'])} |" for a, v in r["per_action"].items()]  # fmt: skip
    if "recognition_own_frames" in report:
        r = report["recognition_own_frames"]
        lines += ["", f"On their own frames (each segment without its share of the transitions): action accuracy "
                  f"{r['timeline']:.3f} (difference {r['difference']:+.3f}); per action: "
                  + ", ".join(f"{a} {v['timeline']:.2f}" for a, v in r["per_action"].items()) + "."]  # fmt: skip
    lines += bars_markdown(report["bars"], "issue 26")
    return "\n".join(lines) + "\n"


# feet report columns: (figure, heading, scale, digits)
FEET_COLUMNS = [("stance_height_p95", "Stance height p95 (cm)", 100, 2), ("stance_on_floor", "Stance on the floor", 1, 2),
                ("below_floor", "Below the floor (cm)", 100, 2), ("planted_share", "Planted share", 1, 2),
                ("skating_ratio", "Skating ratio", 1, 3), ("jitter", "Jitter (m/s³)", 1, 1)]  # fmt: skip


def feet_markdown(report: dict[str, Any]) -> str:
    """A feet report (model/eval/feet.py): per action, the generated clips and the real ones of each corpus,
    each figure as mean (worst), then the bars."""
    duration = "the length estimator's" if report["duration_s"] is None else f"{report['duration_s']} s"
    lines = [f"# Feet on the floor (issue 23): {report['model_id']}, {LABEL}", "",
             f"Generated on {', '.join(report['skeletons'])} × {len(report['seeds'])} seeds, duration {duration}; "
             f"real clips: split `{report['real_split']}` of `{report['data']}`, on their source rigs. A figure is the "
             "mean over clips (the worst clip in brackets); stance figures leave out clips that never stand still."]  # fmt: skip
    for action, a in report["actions"].items():
        rows = {"generated": a["generated"], **{f"real {corpus}": r for corpus, r in a["real"].items()}}
        lines += ["", f"## {action}", ""] + _feet_table(rows)
    if "captions" in report:
        c = report["captions"]
        sample = f"{c['generated']['clips']} motions" + ("" if c["corpus"] is None else f" of {c['corpus']}")
        lines += ["", "## all actions", "", f"{sample} of the split whose action the evaluator knows, each from "
                  "one of its captions at its own length on one of its skeletons, beside the same real clips.",
                  ""]  # fmt: skip
        lines += _feet_table({"generated": c["generated"], "real": c["real"]})
    lines += bars_markdown(report["bars"], "issue 23")
    return "\n".join(lines) + "\n"


SOURCE_COLUMNS = [("top1", "Top 1↑", 1, 3), ("top2", "Top 2↑", 1, 3), ("top3", "Top 3↑", 1, 3), ("fid", "FID↓", 1, 2),
                  ("skeleton_error_mm", "Bone error (mm)↓", 1, 4), ("jitter", "Jitter (m/s³)", 1, 1),
                  ("skating_ratio", "Skating↓", 1, 3), ("stance_height_p95", "Stance height p95 (cm)", 100, 2),
                  ("stance_on_floor", "Stance on floor", 1, 3), ("below_floor", "Below floor (cm)", 100, 2),
                  ("planted_share", "Planted share", 1, 3)]  # fmt: skip


def sources_markdown(report: dict[str, Any]) -> str:
    """A sources report (model/eval/sources.py): one table of rows per source (real clips, then each condition),
    one of accuracies per source and action, the bars."""
    conditions = report["conditions"]
    lines = [
        f"# Per source and per action (issue 23 §2): {report['model_id']}, {LABEL}",
        "",
        LABEL_NOTE,
        "",
        f"Clips of `{report['data']}`: per source and action its `test` clips, or its `train` clips where it has no "
        f"test clip of the action (marked *train captions*; an action with neither, e.g. one only in `test1`, is "
        f"left out), up to {report['clips_per_action']} each; each "
        f"generated {report['seeds']} time(s) per condition at the clip's length: its own caption or a paraphrase "
        f"(`{report['paraphrases']}`), on a preset ({', '.join(report['presets'])}, in turn) or on one of the "
        f"clip's random skeletons. Evaluator: `{report['evaluator']['directory']}`. R-precision in batches of "
        "32, fewer where a source has fewer clips (a last partial batch is left out); FID against the source's "
        "real clips of the evaluated actions and splits: from this few clips it is biased, so compare bundles at "
        "equal settings only. Real clips are on the corpus rig.",
        "",
        "| Source | Motions | " + " | ".join(h for _, h, _, _ in SOURCE_COLUMNS) + " |",
        "|---|---|" + "---|" * len(SOURCE_COLUMNS),
    ]
    for source, measured in report["sources"].items():
        title = (f"{source} ({measured['clips']} clips, batch {measured['r_precision_batch']}, FID vs "
                 f"{measured['reference_clips']})")  # fmt: skip
        for name, row in measured["rows"].items():
            cells = [_figure(row[k], scale, digits) for k, _, scale, digits in SOURCE_COLUMNS]
            lines.append(f"| {title} | {name} | " + " | ".join(cells) + " |")
    baseline = report.get("baseline")
    lines += ["", "## Action accuracy (content head)", ""]
    if baseline:
        same = baseline["evaluator"] == report["evaluator"]["directory"]
        lines += [f"Δ: the worst generated condition's change against `{baseline['model_id']}` (evaluator "
                  f"`{baseline['evaluator']}`" + ("" if same else ", **not this report's: the deltas compare two "
                  "evaluators**") + ").", ""]  # fmt: skip
    lines += [
        "| Source | Action | Clips | Real clips | " + " | ".join(conditions) + (" | Δ worst |" if baseline else " |"),
        "|---|---|---|---|" + "---|" * (len(conditions) + bool(baseline)),
    ]
    for source, rows in report["actions"].items():
        for action, row in rows.items():
            accuracy = row["accuracy"]
            cells = [_figure(accuracy[c]) for c in [*accuracy]]
            delta = [v for c, v in row.get("baseline_delta", {}).items() if c in conditions]
            marks = (" (new)" if row["new"] else "") + (", train captions" if row["train_captions"] else "")
            line = f"| {source} | {action}{marks} | {row['clips']} | " + " | ".join(cells)
            lines.append(line + (f" | {min(delta):+.2f} |" if delta else " | — |" if baseline else " |"))
    if report["skipped_unknown_actions"]:
        lines += ["", "Not counted (the evaluator's content head does not know the action): "
                  + ", ".join(report["skipped_unknown_actions"]) + "."]  # fmt: skip
    lines += bars_markdown(report["bars"], "issue 23")
    return "\n".join(lines) + "\n"


def _feet_table(rows: dict[str, dict[str, Any]]) -> list[str]:
    """A feet table: one row per summary (model/eval/feet.py `summarise_clips`), each figure as mean (worst)."""
    lines = ["| Motion | Clips | No stance | " + " | ".join(h for _, h, _, _ in FEET_COLUMNS) + " | Action accuracy |",
             "|---|---|---|" + "---|" * len(FEET_COLUMNS) + "---|"]  # fmt: skip
    for name, row in rows.items():
        cells = ["—" if row[k] is None else f"{scale * row[k]['mean']:.{d}f} ({scale * row[k]['worst']:.{d}f})"
                 for k, _, scale, d in FEET_COLUMNS]  # fmt: skip
        accuracy = f"{row['accuracy']:.3f}" if "accuracy" in row else "—"
        lines.append(f"| {name} | {row['clips']} | {row['no_stance']} | {' | '.join(cells)} | {accuracy} |")
    return lines


def text_control_markdown(tc: dict[str, Any], title: str) -> list[str]:
    """Lines of one text-control section: accuracy per skeleton and per action, then the missed prompts."""
    duration = tc["duration_s"] if isinstance(tc["duration_s"], str) else f"{tc['duration_s']} s"
    lines = ["", f"## Text control: paraphrased prompts, {title} (content head of the project evaluator)", "",
             f"{tc['prompts']} prompts × {tc['generations_per_prompt_and_skeleton']} seed(s), duration: "
             f"{duration} (mean {tc['mean_duration_s']:.1f} s); "
             f"same action on all skeletons: {tc['same_action_on_all_skeletons']:.3f}"
             + (f"; skipped (unknown to the evaluator): {', '.join(tc['skipped_unknown_actions'])}"
                if tc["skipped_unknown_actions"] else ""), "",
             "| Skeleton | Accuracy | Skeleton error (mm) |", "|---|---|---|"]  # fmt: skip
    lines += [f"| {n} | {r['accuracy']:.3f} | {r['skeleton_error_mm']:.4f} |" for n, r in tc["per_skeleton"].items()]
    names = list(tc["per_action"])
    lines += [
        "",
        "Accuracy per action:",
        "",
        "| Action | " + " | ".join(names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    lines += [f"| {a} | " + " | ".join(f"{tc['per_action'][n][a]:.2f}" for n in names) + " |"
              for a in tc["per_action"][names[0]]]  # fmt: skip
    missed = sorted((r for r in tc["per_prompt"] if r["accuracy"] < 1), key=lambda r: r["accuracy"])
    if missed:
        lines += ["", "Prompts not always recognised (all skeletons and seeds; what the evaluator took them for):",
                  "", "| Prompt | Action | Accuracy | Classified as |", "|---|---|---|---|"]  # fmt: skip
        lines += [
            f"| {r['prompt']} | {r['action']} | {r['accuracy']:.2f} | " + _counts(r["classified_as"]) + " |"
            for r in missed
        ]
    return lines


def write_report(report: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """<out>/eval_<kind>_<split>.{json,md} (eval_<kind>.{json,md} for a report of no split)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / "_".join(["eval", report["kind"]] + ([report["split"]] if "split" in report else []))
    stem.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    stem.with_suffix(".md").write_text(render_markdown(report))
    return stem.with_suffix(".json"), stem.with_suffix(".md")


def describe_rotation_weight(options: RestorationOptions) -> float | dict[str, float]:
    """JSON form of the restoration's rotation weight: a number, or {bone: weight} for the bones above 0, in
    skeleton order."""
    if not isinstance(options.rotation_weight, dict):
        return float(options.rotation_weight)
    return {name: float(w) for name, w in zip(JOINT_NAMES, options.bone_weights().tolist()) if w > 0}
