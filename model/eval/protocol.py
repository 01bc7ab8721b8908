"""The evaluation protocol (MoMask's, method-notes §1.5) and how repeats are summarised.

The split is shuffled and cut into full batches of 32; each motion gets one random caption and a length rounded
down to a multiple of 4 (one time in three one unit shorter), cropped at a random start (model/eval/clips.py);
R-precision and matching score within batches, FID against the real motions of the same repeat, diversity over
300 pairs, multimodality from 30 generations of each text of the first 3 batches (10 pairs); 20 repeats
reported as mean ± 1.96·σ/√20. `QUICK` is a reduced protocol for the test suite. A split smaller than the
protocol needs (the test fixture) shrinks the batch and pair counts to fit; the report records the protocol
actually used.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..metrics import mean_and_interval


@dataclass(frozen=True)
class Protocol:
    batch_size: int = 32
    repeats: int = 20
    max_batches: int | None = None  # None: every full batch of the split
    mm_batches: int = 3  # multimodality: texts of the first mm_batches batches ...
    mm_samples: int = 30  # ... generated this many times each ...
    mm_pairs: int = 10  # ... compared over this many random pairs
    diversity_pairs: int = 300
    prompt_seeds: int = 3  # text control: generations per (prompt, skeleton)
    token_motions: int = 64  # token invariance: motions encoded on 3 skeletons

    def fitted(self, motions: int) -> Protocol:
        """This protocol shrunk to what a split of `motions` motions can give (the full one on `test`)."""
        batch = min(self.batch_size, motions)
        batches = motions // batch if self.max_batches is None else min(self.max_batches, motions // batch)
        return replace(
            self,
            batch_size=batch,
            max_batches=batches,
            mm_batches=min(self.mm_batches, batches),
            diversity_pairs=min(self.diversity_pairs, batch * batches),
            token_motions=min(self.token_motions, motions),
        )


FULL = Protocol()
QUICK = Protocol(
    repeats=2, max_batches=2, mm_batches=1, mm_samples=3, mm_pairs=2, diversity_pairs=50, prompt_seeds=1,
    token_motions=8,
)  # fmt: skip


def summarise(per_repeat: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "ci95"}} over repeats (MoMask: mean ± 1.96·σ/√n)."""
    out = {}
    for key in per_repeat[0]:
        mean, interval = mean_and_interval([r[key] for r in per_repeat])
        out[key] = {"mean": mean, "ci95": interval}
    return out
