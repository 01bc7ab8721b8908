"""Captions from (content, style) labels: several templates, synonyms and subjects (captions.yaml).

Two vocabularies share the subjects, nouns and styles: the corpus one (the dataset's captions) and the
training-time paraphrases (other templates and action wordings; configs/t2m `text_augmentation`)."""

from __future__ import annotations

import re
import zlib
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

VOCABULARY_FILE = Path(__file__).with_name("captions.yaml")


VOCABULARIES = ("corpus", "paraphrases")


@lru_cache(maxsize=2)
def vocabulary(kind: str = "corpus") -> dict[str, Any]:
    """The corpus vocabulary, or the same with the paraphrase templates and action wordings."""
    if kind not in VOCABULARIES:
        raise ValueError(f"caption vocabulary must be one of {', '.join(VOCABULARIES)}")
    raw = yaml.safe_load(VOCABULARY_FILE.read_text())
    return raw if kind == "corpus" else {**raw, **raw["paraphrases"]}


def mirror_label(content: str) -> str:
    """The content label of the left/right mirrored motion ("wave-left-hand" ↔ "wave-right-hand")."""
    return content.replace("left", "@").replace("right", "left").replace("@", "right")


def unknown_action(label: str) -> str:
    """The wording of a label captions.yaml lacks (a corpus built with default captions): its words.
    "jogLeftCircle4Steps" → "performs the motion 'jog left circle 4 steps'"."""
    words = " ".join(re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+", label)).lower()
    return f"performs the motion '{words or label}'"


UNSTYLED = "unstyled"  # the captions.yaml style of sources without style labels (style None)


def make_captions(content: str, style: str | None, count: int, rng: np.random.Generator,
                  kind: str = "corpus") -> list[str]:  # fmt: skip
    """`count` distinct captions (as far as the vocabulary allows) for one labelled motion. An action without
    paraphrases takes the corpus wordings; one without any, its label's words (`unknown_action`)."""
    vocab = vocabulary(kind)
    actions = (
        vocab["contents"].get(content) or vocabulary("corpus")["contents"].get(content) or [unknown_action(content)]
    )
    phrases = vocab["styles"][style or UNSTYLED]
    captions: list[str] = []
    for _ in range(count * 10):
        template = vocab["templates"][rng.integers(len(vocab["templates"]))]
        if "{clause_front}" in template and not any(phrases["clause_front"]):  # unstyled: no "A person, squats."
            continue
        text = template.format(
            subject=rng.choice(vocab["subjects"]),
            noun=rng.choice(vocab["nouns"]),
            action=rng.choice(actions),
            clause=rng.choice(phrases["clause"]),
            clause_front=rng.choice(phrases["clause_front"]),
            adjective=rng.choice(phrases["adjective"]),
        )
        text = text[0].upper() + text[1:]
        if text not in captions:
            captions.append(text)
        if len(captions) == count:
            break
    return captions


def paraphrase_pool(content: str, style: str | None, count: int, seed: int) -> list[str]:
    """The training-time paraphrases of one label (configs/t2m `text_augmentation`: per_label, seed): seeded by
    the seed and the label, so the training job and a bundle's vocabulary (model/vocabulary.py) draw the same."""
    rng = np.random.default_rng([seed, zlib.crc32(f"{content}/{style}".encode())])
    return make_captions(content, style, count, rng, kind="paraphrases")
