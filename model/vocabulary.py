"""What a bundle knows, so that every generation can say how well its prompt is covered.

A bundle's vocabulary is the actions and styles it was trained on and an index of its training captions' text
embeddings (the bundle's own text encoder), in two files beside its weights:

    vocabulary.json           actions, styles, the training captions by (action, style), the out-of-vocabulary
                              threshold and how it was chosen, where the captions came from
    vocabulary.safetensors    "embeddings": (captions, D) float16 unit vectors, in the order of the captions

    text_match = max(0, max over training captions c of cos(e(prompt), e(c)))

with e the bundle's text encoder (unit vectors; the stored float16 ones are renormalised on loading), so 1 is a
training caption word for word. out_of_vocabulary = text_match < threshold. The threshold is chosen on
development prompts (configs/eval/vocabulary_dev.yaml: actions no training source has, and other wordings of
trained ones) by `choose_threshold`. A bundle without these files (older ones, test bundles) still serves: its
results carry no text_match, and a request that asks to reject unknown text is refused as such (422).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from safetensors.torch import load_file, save_file

from .dataset.captions import paraphrase_pool
from .paths import CONFIG_DIR
from .request import RequestError
from .text_encoder import TextEncoder

FORMAT = "omniskel-vocabulary/1"
VOCABULARY_FILE = "vocabulary.json"
EMBEDDINGS_FILE = "vocabulary.safetensors"
# The development prompts the threshold is chosen on: ours, and the text-to-motion ones (known actions only).
DEV_PROMPTS = (CONFIG_DIR / "eval" / "vocabulary_dev.yaml", CONFIG_DIR / "eval" / "dev_paraphrases.yaml")
HELD_OUT_PROMPTS = CONFIG_DIR / "eval" / "paraphrases.yaml"  # the text-control prompts: reported, never chosen on
# issue 23: at least 80 % of the prompts of unknown actions flagged, at most 10 % of the paraphrases of known ones
BARS = (0.8, 0.1)
NEAREST_ACTIONS = 3  # how many known actions a refusal suggests
TEXT_MATCH_RULE = "max(0, max cosine similarity of the prompt's text embedding to the training captions'), at most 1"


@dataclass
class Vocabulary:
    """A bundle's vocabulary (see the module docstring). labels[i] is (action, style) of captions[i]."""

    actions: list[str]
    styles: list[str]
    captions: list[str]
    labels: list[tuple[str, str]]
    embeddings: torch.Tensor  # (N, D) float32 unit vectors
    threshold: float
    text_encoder: dict[str, Any]  # the reference of the encoder that made the embeddings
    about: dict[str, Any]  # where the captions came from and how the threshold was chosen (vocabulary.json)

    def to(self, device: str | torch.device) -> Vocabulary:
        """The same vocabulary with its index on `device` (where the pipeline's text embeddings are)."""
        return replace(self, embeddings=self.embeddings.to(device))

    def text_match(self, texts: torch.Tensor) -> torch.Tensor:
        """(B, D) prompt embeddings → (B,) text_match, on the CPU."""
        similarity = _unit(texts.to(self.embeddings.device, torch.float32)) @ self.embeddings.T  # (B, N)
        return similarity.max(dim=1).values.clamp(0.0, 1.0).cpu()

    def nearest_actions(self, text: torch.Tensor, count: int = NEAREST_ACTIONS) -> list[tuple[str, str, float]]:
        """The `count` actions closest to one (D,) prompt embedding, each with its closest training caption and
        that caption's text_match, best first."""
        similarity = (_unit(text.to(self.embeddings.device, torch.float32)[None]) @ self.embeddings.T)[0].cpu()
        best: dict[str, tuple[str, float]] = {}
        for i in similarity.argsort(descending=True).tolist():
            action = self.labels[i][0]
            if action not in best:
                best[action] = (self.captions[i], min(max(0.0, float(similarity[i])), 1.0))
                if len(best) == count:
                    break
        return [(action, caption, score) for action, (caption, score) in best.items()]


def describe_vocabulary(vocabulary: Vocabulary | None) -> dict[str, Any] | None:
    """What GET /v1/models says of a bundle's vocabulary (None: it has none)."""
    if vocabulary is None:
        return None
    return {"actions": vocabulary.actions, "styles": vocabulary.styles, "threshold": vocabulary.threshold,
            "text_match": TEXT_MATCH_RULE, "captions": len(vocabulary.captions)}  # fmt: skip


def _unit(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=-1, keepdim=True).clamp_min(1e-8)


# ---- per request: the pipeline's text stage ----


class OutOfVocabularyError(RequestError):
    """A prompt below the bundle's threshold, with unknown_text "reject": `details` says its text_match and
    names the nearest known actions with example wordings (their closest training captions)."""

    summary = "out of vocabulary"


@dataclass(frozen=True)
class TextCheck:
    """One prompt against the bundle's vocabulary (None and None without one). refusal: the error the request
    gets instead of a motion (unknown_text "reject"), None when it is generated."""

    text_match: float | None
    out_of_vocabulary: bool | None
    refusal: RequestError | None = None


def check_texts(vocabulary: Vocabulary | None, texts: torch.Tensor, unknown_text: list[str]) -> list[TextCheck]:
    """Each row's check: texts (B, D) its prompt embeddings, unknown_text its "generate" or "reject"."""
    if vocabulary is None:
        msg = "this model bundle has no vocabulary (`omniskel bundle vocabulary` adds one), so it cannot tell unknown text"
        refusal = RequestError([{"loc": ["unknown_text"], "msg": f"{msg}; use 'generate'"}])
        return [TextCheck(None, None, refusal if choice == "reject" else None) for choice in unknown_text]
    checks = []
    for text, score, choice in zip(texts, vocabulary.text_match(texts).tolist(), unknown_text):
        unknown = score < vocabulary.threshold
        refusal = _refusal(vocabulary, text, score) if unknown and choice == "reject" else None
        checks.append(TextCheck(score, unknown, refusal))
    return checks


def _refusal(vocabulary: Vocabulary, text: torch.Tensor, score: float) -> OutOfVocabularyError:
    details = [{"loc": ["text"], "msg": f"text_match {score:.3f} is below this model's threshold "
                f"{vocabulary.threshold:.3f}: it was not trained on anything like this prompt"}]  # fmt: skip
    details += [
        {"loc": ["text"], "msg": f"nearest known action: {action}, e.g. {caption!r} (text_match {match:.3f})"}
        for action, caption, match in vocabulary.nearest_actions(text)
    ]
    return OutOfVocabularyError(details)


# ---- the files ----


def load_vocabulary(bundle_dir: str | Path, encoder: TextEncoder) -> Vocabulary | None:
    """The bundle's vocabulary, or None when it has none. Its embeddings must come from `encoder`'s kind and
    width (a bundle loaded with another text encoder gets no vocabulary: its similarities would mean nothing)."""
    bundle_dir = Path(bundle_dir)
    if not (bundle_dir / VOCABULARY_FILE).is_file():
        return None
    data = json.loads((bundle_dir / VOCABULARY_FILE).read_text())
    if data.get("format") != FORMAT:
        raise ValueError(
            f"{bundle_dir / VOCABULARY_FILE}: unsupported format {data.get('format')!r}, expected {FORMAT}"
        )
    if data["text_encoder"] != encoder.reference:
        return None
    captions = [(group["action"], group["style"], text) for group in data["captions"] for text in group["texts"]]
    embeddings = load_file(str(bundle_dir / EMBEDDINGS_FILE))["embeddings"].float()
    if embeddings.shape != (len(captions), encoder.dim):
        raise ValueError(f"{bundle_dir / EMBEDDINGS_FILE}: shape {tuple(embeddings.shape)}, expected "
                         f"({len(captions)}, {encoder.dim})")  # fmt: skip
    fields = ("format", "text_encoder", "actions", "styles", "threshold", "text_match", "captions")
    about = {key: value for key, value in data.items() if key not in fields}
    return Vocabulary(
        actions=data["actions"],
        styles=data["styles"],
        captions=[text for _, _, text in captions],
        labels=[(action, style) for action, style, _ in captions],
        embeddings=_unit(embeddings),
        threshold=float(data["threshold"]),
        text_encoder=data["text_encoder"],
        about=about,
    )


def save_vocabulary(bundle_dir: str | Path, vocabulary: Vocabulary) -> None:
    """Write the two files; the captions go by runs of one (action, style), in the order of the embeddings."""
    bundle_dir = Path(bundle_dir)
    pairs = zip(vocabulary.labels, vocabulary.captions)
    groups = [(label, [text for _, text in run]) for label, run in itertools.groupby(pairs, key=lambda p: p[0])]
    data = {
        "format": FORMAT,
        "text_encoder": vocabulary.text_encoder,
        "actions": vocabulary.actions,
        "styles": vocabulary.styles,
        "threshold": vocabulary.threshold,
        "text_match": TEXT_MATCH_RULE,
        **vocabulary.about,
        "captions": [{"action": action, "style": style, "texts": texts} for (action, style), texts in groups],
    }
    (bundle_dir / VOCABULARY_FILE).write_text(json.dumps(data, indent=1) + "\n")
    save_file({"embeddings": vocabulary.embeddings.to(torch.float16).contiguous()}, str(bundle_dir / EMBEDDINGS_FILE))


# ---- building one: the training captions, the index, the threshold ----


def training_captions(dataset: str | Path, splits: Iterable[str] = ("train",),
                      text_augmentation: dict[str, Any] | None = None) -> dict[tuple[str, str | None], list[str]]:  # fmt: skip
    """(action, style) → its distinct training captions: the captions of a built dataset's `splits`
    (motions.json) and, when the token models were trained with `text_augmentation` (share > 0), each label's
    paraphrase pool, drawn as the training job draws it."""
    found: dict[tuple[str, str | None], set[str]] = {}
    for split in splits:
        for motion in json.loads((Path(dataset) / split / "motions.json").read_text()):
            found.setdefault((motion["content"], motion["style"]), set()).update(motion["captions"])
    augmentation = text_augmentation or {}
    if augmentation.get("share", 0) > 0:
        for content, style in found:
            pool = paraphrase_pool(content, style, augmentation.get("per_label", 24), augmentation.get("seed", 0))
            found[content, style].update(pool)
    by_label = sorted(found.items(), key=lambda item: (item[0][0], item[0][1] or ""))  # style None: unstyled source
    return {label: sorted(texts) for label, texts in by_label}


def build_vocabulary(encoder: TextEncoder, captions: dict[tuple[str, str], list[str]], about: dict[str, Any],
                     prompts: Iterable[str | Path] = DEV_PROMPTS) -> Vocabulary:  # fmt: skip
    """The index of `captions` (training_captions) and its threshold, chosen on the development `prompts` files
    (all of them together)."""
    labels = [label for label, texts in captions.items() for _ in texts]
    texts = [text for group in captions.values() for text in group]
    embeddings = torch.cat([encoder.encode(texts[i : i + 256]) for i in range(0, len(texts), 256)])
    vocabulary = Vocabulary(
        actions=sorted({action for action, _ in labels}),
        styles=sorted({style for _, style in labels if style is not None}),  # unstyled sources add none
        captions=texts,
        labels=labels,
        embeddings=_unit(embeddings.float()),
        threshold=0.0,
        text_encoder=encoder.reference,
        about=about,
    )
    prompts = list(prompts)
    sets = [prompt_sets(path, vocabulary.actions) for path in prompts]
    unknown, known = [p for u, _ in sets for p in u], [p for _, k in sets for p in k]
    if not unknown or not known:
        raise ValueError("the threshold needs unknown prompts and known ones of this vocabulary's actions; "
                         f"{', '.join(map(str, prompts))} have {len(unknown)} and {len(known)}")  # fmt: skip
    vocabulary.threshold = choose_threshold(_scores(vocabulary, encoder, unknown), _scores(vocabulary, encoder, known))
    vocabulary.about = {**about, "threshold_chosen_on": [str(_relative(path)) for path in prompts],
                        **flag_rates(vocabulary, encoder, unknown, known)}  # fmt: skip
    return vocabulary


def choose_threshold(unknown: np.ndarray, known: np.ndarray, bars: tuple[float, float] = BARS) -> float:
    """The threshold (text_match below it: out of vocabulary) that keeps the most room to both bars: it maximises
    min(share of unknown prompts flagged − bars[0], bars[1] − share of known prompts flagged); among equally good
    ones, the middle of the widest gap between two scores. Rounded to 3 decimals."""
    scores = np.unique(np.concatenate([unknown, known]))
    candidates = np.concatenate([[scores[0]], (scores[1:] + scores[:-1]) / 2, [scores[-1] + 1e-6]])
    room = np.array([min((unknown < t).mean() - bars[0], bars[1] - (known < t).mean()) for t in candidates])
    best = np.flatnonzero(np.isclose(room, room.max()))
    gaps = np.array([_gap(scores, candidates[i]) for i in best])
    return round(float(candidates[best[gaps.argmax()]]), 3)


def _gap(scores: np.ndarray, t: float) -> float:
    below, above = scores[scores < t], scores[scores >= t]
    return (above.min() if len(above) else t) - (below.max() if len(below) else t)


def prompt_sets(path: str | Path, actions: Iterable[str]) -> tuple[list[str], list[str]]:
    """A prompt file's (unknown, known) prompts for a bundle of `actions`: unknown are its `unknown` prompts and
    those of actions the bundle lacks, known those of its actions (`known` or, as in the text-control file,
    `actions`: action → prompts)."""
    data = yaml.safe_load(Path(path).read_text())
    by_action, actions = data.get("known") or data.get("actions") or {}, set(actions)
    lacking = [p for action, prompts in by_action.items() if action not in actions for p in prompts]
    return [*data.get("unknown", []), *lacking], [p for action in sorted(actions) for p in by_action.get(action, [])]


def _scores(vocabulary: Vocabulary, encoder: TextEncoder, prompts: list[str]) -> np.ndarray:
    return vocabulary.text_match(encoder.encode(prompts)).numpy() if prompts else np.zeros(0)


def flag_rates(vocabulary: Vocabulary, encoder: TextEncoder, unknown: list[str], known: list[str]) -> dict[str, Any]:
    """How many of each set the vocabulary flags out of vocabulary, and which prompts it gets wrong."""
    u, k = _scores(vocabulary, encoder, unknown), _scores(vocabulary, encoder, known)
    out: dict[str, Any] = {}
    if unknown:
        out |= {"unknown_prompts": len(u), "unknown_flagged": round(float((u < vocabulary.threshold).mean()), 4),
                "unknown_max_text_match": round(float(u.max()), 4)}  # fmt: skip
    if known:
        out |= {"known_prompts": len(k), "known_flagged": round(float((k < vocabulary.threshold).mean()), 4),
                "known_min_text_match": round(float(k.min()), 4)}  # fmt: skip
    missed = [(p, s) for p, s in zip(unknown, u) if s >= vocabulary.threshold]
    missed += [(p, s) for p, s in zip(known, k) if s < vocabulary.threshold]
    if missed:
        out["wrong"] = {p: round(float(s), 4) for p, s in missed}
    return out


def _relative(path: str | Path) -> Path:
    path = Path(path).resolve()
    return path.relative_to(CONFIG_DIR.parent) if path.is_relative_to(CONFIG_DIR.parent) else path


def dataset_vocabulary(encoder: TextEncoder, dataset: str | Path, splits: list[str],
                       text_augmentation: dict[str, Any] | None,
                       prompts: Iterable[str | Path] = DEV_PROMPTS) -> Vocabulary:  # fmt: skip
    """The vocabulary of a bundle trained on `dataset`'s `splits` (with `text_augmentation` paraphrases)."""
    card_file = Path(dataset) / "card.json"
    card = json.loads(card_file.read_text()) if card_file.is_file() else {}
    about = {
        "dataset": {  # the build's identity (`omniskel data build` card.json), not where it happened to be
            "splits": list(splits),
            "cache_key": card.get("cache_key"),
            "sources": {
                name: {"path": s.get("path"), "licence": s.get("licence")}
                for name, s in card.get("sources", {}).items()
            },
        },
        "text_augmentation": dict(text_augmentation or {}),
    }
    return build_vocabulary(encoder, training_captions(dataset, splits, text_augmentation), about, prompts)


# ---- command line: `omniskel bundle vocabulary` and `omniskel eval vocabulary` ----


def add_bundle_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", required=True, help="bundle directory to add the vocabulary to")
    parser.add_argument("--dataset", required=True, help="the built dataset its networks were trained on "
                        "(`omniskel data build --out DIR`)")  # fmt: skip
    parser.add_argument("--splits", nargs="+", default=["train"],
                        help="the dataset splits it was trained on (models/default: train val, built before val)")  # fmt: skip
    parser.add_argument("--text-augmentation", default=None,
                        help="t2m config (configs/t2m/*.yaml) whose `text_augmentation` paraphrases the token models "
                             "were trained with; omitted: the bundle's t2m.json")  # fmt: skip
    parser.add_argument("--prompts", nargs="+", default=[str(p) for p in DEV_PROMPTS],
                        help="development prompt files the threshold is chosen on (`unknown` prompts, and `known` "
                             "or `actions` prompts by action)")  # fmt: skip


def run_bundle(args: argparse.Namespace) -> int:
    from .bundle import BundleError, load_bundle
    from .config import read_config

    try:
        bundle = load_bundle(args.bundle)
        config = read_config(args.text_augmentation) if args.text_augmentation else bundle.config.to_dict()
        vocabulary = dataset_vocabulary(bundle.text_encoder, args.dataset, args.splits,
                                        config.get("text_augmentation"), args.prompts)  # fmt: skip
        save_vocabulary(args.bundle, vocabulary)
    except (BundleError, OSError, ValueError, KeyError) as exc:
        print(f"omniskel bundle vocabulary: {exc}", file=sys.stderr)
        return 2
    summary = {"captions": len(vocabulary.captions), "actions": vocabulary.actions, "styles": vocabulary.styles,
               "threshold": vocabulary.threshold, **vocabulary.about}  # fmt: skip
    print(json.dumps(summary, indent=2))
    return 0


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=None, help="model bundle (default: the bundled models/default)")
    parser.add_argument("--prompts", nargs="+", default=[str(p) for p in (*DEV_PROMPTS, HELD_OUT_PROMPTS)],
                        help="prompt files: `unknown` prompts and `known` (or `actions`) prompts by action")  # fmt: skip


def run_eval(args: argparse.Namespace) -> int:
    """Prints, per prompt file, the share of unknown prompts flagged and of known ones flagged (the bars: ≥ 0.8
    and ≤ 0.1), with the prompts it gets wrong."""
    from .bundle import DEFAULT_BUNDLE, load_bundle

    bundle = load_bundle(args.bundle or DEFAULT_BUNDLE)
    if bundle.vocabulary is None:
        print(f"omniskel eval vocabulary: bundle {bundle.model_id} has no vocabulary", file=sys.stderr)
        return 2
    report = {"model_id": bundle.model_id, "threshold": bundle.vocabulary.threshold, "text_match": TEXT_MATCH_RULE}
    for path in args.prompts:
        unknown, known = prompt_sets(path, bundle.vocabulary.actions)
        report[str(_relative(path))] = flag_rates(bundle.vocabulary, bundle.text_encoder, unknown, known)
    print(json.dumps(report, indent=2))
    return 0
