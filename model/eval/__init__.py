"""Evaluation suite in the paper's terms (§4, Tables 1–2, Fig. 4), measured with the project evaluator.

One concern per module, in the order a report is built:

    protocol         MoMask's protocol (batches, repeats, pair counts) and the mean ± interval over repeats
    judge            the project evaluator with its text encoder: embeddings and action labels of any motion
    style            style accuracy read off the nearest (action, style) label
    clips            the clips of one repeat, shared by every row so that rows are comparable
    rows             one metric row (FID, R-precision, matching, style, physical metrics), for every table
    vae_validation   the SR-VAE's validation metrics on fixed paired windows (training logs them too)
    reconstruction   Table 1 analogue: SR-VAE cross-skeleton reconstruction and its restorations
    token_invariance paper §4.1 / Fig. 4: base-layer tokens of one motion on several skeletons
    generation       what the evaluation asks a generator for, and the bundle's pipeline as one
    text_to_motion   Table 2 analogue: generation on the canonical and the split's own skeletons
    text_control     paraphrased prompts of our own on several skeletons, judged by the content head
    timeline         issue 26: transition pops, exact bones, segment recognition, loop seams, in-place travel
    feet             issue 23: how generated walks and runs meet the floor, beside the corpus' real ones
    sources          issue 23: a bundle per source and per action of a mixed dataset, against a baseline bundle
    bars             the quality bars (issues 7, 23 and 26)
    report           the report as JSON and markdown tables
    commands         `omniskel eval t2m`, `omniskel eval vae`, `omniskel eval timeline`, `omniskel eval feet` and
                     `omniskel eval sources`

Every distribution metric is computed with the project evaluator (model/evaluator.py) and labelled so:
comparable within this project, not with HumanML3D papers. Metric formulas: model/metrics.py.
"""
