"""Batched text-to-motion inference: text + target skeleton in, motion on exactly that skeleton out.

Paper §3.4, one batched function for the CLI and the service:

    texts ──text encoder──▶ (B, D), and (B, L, D) word pieces for a `word_attention` masked transformer
    ──length estimator (if no duration)──▶ token counts n_i
    masked transformer: all-[MASK] (B, N) → `steps` rounds of CFG logits → sample → keep the confident
    residual transformer: layers 1..Q−1, one CFG pass each                        → indices (B, N, Q)
    SR-VAE decoder with each request's own skeleton features → (B, 4N, 22, 21) normalised features
    denormalise → restoration.restore: joint positions (RIC) → MRO with the skeleton's bone lengths → floor
    contact → foot pinning (leg IK) → crop

CFG is one forward over [conditional; unconditional] rows (conditional only when every scale in the batch is
1). Every random draw of request i comes from its own `torch.Generator` (seeded by the request), with shapes
that depend on that request only, so a request gives the same tokens alone or in any batch. The decoder is
convolutional in time, so padding to a common length would change a clip's last frames; it runs once per group
of equal token counts instead.

The request and its limits are model/request.py; this module's result type completes the contract the CLI and
the service build on.
"""

from __future__ import annotations

import math
import os
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from .bundle import Bundle, BundleError, load_bundle
from .features import skeleton_features
from .mask_transformer import cosine_schedule
from .request import (
    DURATION_RANGE_S,
    PIPELINE_STAGES,
    GenerationRequest,
    RequestError,
    SamplingOptions,
    sampling_from_dict,
    validate_request,
)
from .restoration import RestorationOptions, restoration_from_dict, restore
from .text_encoder import pad_words

FPS = 20


@dataclass
class GenerationResult:
    """Motion on the request's skeleton, restored. positions: (T, 22, 3) float32 metres at 20 fps, bone lengths
    exactly the skeleton's; features: (T, 22, 21) float32 denormalised decoder features (rotations etc.)."""

    positions: np.ndarray
    frames: int
    duration_s: float
    seed: int
    timings: dict[str, float]  # seconds per batch stage (PIPELINE_STAGES) and "total"; shared by the batch
    model_id: str
    features: np.ndarray | None = None
    tokens: np.ndarray | None = None  # (ceil(frames / 4), Q) int64 SR-VAE codes, layer 0 first


class RequestCancelledError(Exception):
    """The caller's should_cancel(i) returned True between two stages; the request was dropped."""


def bundle_sampling(bundle: Bundle) -> SamplingOptions:
    """The bundle's sampling defaults: bundle.json "sampling" (chosen when the bundle was built), else the paper's."""
    try:
        return sampling_from_dict(bundle.manifest.get("sampling", {}))
    except ValueError as exc:
        raise BundleError(f"bundle {bundle.model_id}: bad sampling defaults: {exc}") from exc


class DeviceUnavailableError(RuntimeError):
    """A device was asked for by name and this process cannot use it."""


def bundle_restoration(bundle: Bundle) -> RestorationOptions:
    """The bundle's restoration options: bundle.json "restoration" (any subset of the fields), else the defaults."""
    try:
        return restoration_from_dict(bundle.manifest.get("restoration", {}))
    except ValueError as exc:
        raise BundleError(f"bundle {bundle.model_id}: bad restoration options: {exc}") from exc


def pick_device(device: str | torch.device | None = None) -> torch.device:
    """The given device, else CUDA, else Apple MPS, else CPU. A CUDA device asked for by name must be usable:
    a GPU deployment whose driver or torch build does not fit stops here, instead of serving on the CPU."""
    if device is not None:
        chosen = torch.device(device)
        if chosen.type == "cuda" and not torch.cuda.is_available():
            build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
            raise DeviceUnavailableError(
                f"device {chosen} was asked for, but torch {torch.__version__} ({build}) sees no usable CUDA GPU "
                "(driver, container runtime or device visibility); use device auto or cpu to run on the CPU"
            )
        return chosen
    if torch.cuda.is_available():
        return torch.device("cuda")
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return torch.device("mps")
    return torch.device("cpu")


def available_cores() -> int:
    """Cores this process may really use: its CPU affinity, capped by a cgroup v2 CPU quota (containers)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
        if quota != "max":
            cores = min(cores, math.ceil(int(quota) / int(period)))
    except (OSError, ValueError):
        pass
    return max(1, cores)


def configure_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads: `threads` if given, else torch's default capped at the usable cores (its
    default counts the host's cores, which oversubscribes a CPU-limited container). Returns the count."""
    if threads:
        torch.set_num_threads(threads)
    elif not os.environ.get("OMP_NUM_THREADS") and torch.get_num_threads() > available_cores():
        torch.set_num_threads(available_cores())
    return torch.get_num_threads()


def sample_tokens(
    logits: torch.Tensor, temperature: torch.Tensor, keep: torch.Tensor, uniform: torch.Tensor
) -> torch.Tensor:
    """Top-k sampling of (M, K) logits by Gumbel-max over the k best codes: row m keeps its keep[m] most
    likely codes and divides them by temperature[m]. uniform: (M, ≥ max keep) U(0, 1) noise, column r for
    the r-th best code (only the first keep[m] columns of row m are used). Returns (M,) codes."""
    kmax = int(keep.max())
    values, codes = logits.topk(kmax, dim=-1)  # (M, kmax), best first
    gumbel = -torch.log(-torch.log(uniform[:, :kmax].clamp(1e-20, 1.0 - 1e-7)))
    score = (values / temperature[:, None] + gumbel).masked_fill(
        torch.arange(kmax, device=logits.device)[None] >= keep[:, None], -torch.inf
    )
    return codes.gather(-1, score.argmax(-1, keepdim=True))[:, 0]


class _Batch:
    """State of the requests still running, one row each. `select` drops cancelled rows."""

    def __init__(self, rows: list[int], requests: list[GenerationRequest], num_codes: int, device: torch.device):
        self.rows = rows  # index of each row's request in the caller's list
        self.seeds = [r.seed if r.seed is not None else random.SystemRandom().randrange(2**31) for r in requests]
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.durations = [r.duration_s for r in requests]
        opts = [r.sampling for r in requests]
        self.steps = [o.steps for o in opts]
        self.guidance_mask = torch.tensor([o.guidance_mask for o in opts], device=device)
        self.guidance_res = torch.tensor([o.guidance_res for o in opts], device=device)
        self.temperature = torch.tensor([o.temperature for o in opts], device=device)
        self.keep = torch.tensor(
            [max(1, math.ceil((1.0 - o.filtered_out_fraction) * num_codes)) for o in opts], device=device
        )
        lengths = torch.stack([torch.as_tensor(r.skeleton.bone_lengths, dtype=torch.float32) for r in requests])
        self.bone_lengths = lengths.to(device)  # (B, 22)
        self.skeletons = skeleton_features(lengths).to(device)  # (B, 22, 11)
        self.texts = [r.text for r in requests]
        self.text = torch.empty(0)  # (B, D) after the text stage
        self.words: torch.Tensor | None = None  # (B, L, D) word-piece features, for a word_attention model
        self.words_valid: torch.Tensor | None = None  # (B, L) bool
        self.frames: list[int] = []
        self.tokens: list[int] = []
        self.ids = torch.empty(0, dtype=torch.long)  # (B, N, Q) after the token stages
        self.features: list[torch.Tensor] = []  # per row (frames, 22, 21), denormalised
        self.positions: list[torch.Tensor] = []  # per row (frames, 22, 3), restored

    def __len__(self) -> int:
        return len(self.rows)

    def select(self, keep: list[int]) -> None:
        index, n = torch.tensor(keep, dtype=torch.long), len(self.rows)
        for name, value in list(vars(self).items()):
            if isinstance(value, list):
                setattr(self, name, [value[k] for k in keep] if len(value) else value)
            elif isinstance(value, torch.Tensor) and value.numel() and value.shape[0] == n:
                setattr(self, name, value[index.to(value.device)])

    def valid(self, device: torch.device) -> torch.Tensor:
        """(B, N) True at each row's real token positions, N = the longest row."""
        n = torch.tensor(self.tokens, device=device)
        return torch.arange(int(n.max()), device=device)[None] < n[:, None]

    def sample(self, logits: torch.Tensor, where: torch.Tensor) -> torch.Tensor:
        """Codes (M,) sampled at the True positions of `where` (B, N) from logits (B, N, K), in row-major
        order, each with its request's temperature and top-k. Request i draws a (count_i, keep_i) noise
        block from its own generator: shapes of its own, so its draws never depend on the rest of the batch."""
        counts = where.sum(1).tolist()
        keep = self.keep.tolist()
        noise = torch.full((sum(counts), max(keep)), 0.5)
        row = 0
        for g, c, k in zip(self.generators, counts, keep):
            if c:
                noise[row : row + c, :k] = torch.rand(c, k, generator=g)
                row += c
        owner = where.nonzero()[:, 0]  # (M,) batch row of each sampled position
        return sample_tokens(logits[where], self.temperature[owner], self.keep[owner], noise.to(logits.device))


class Pipeline:
    """Loaded model bundle + the batched generation function. Build with `Pipeline.from_bundle`.
    restoration: how decoded motion is put on the requested skeleton (`restoration.RestorationOptions`);
    None: the bundle's (bundle.json "restoration", else the defaults)."""

    def __init__(self, bundle: Bundle, device: str | torch.device | None = None, threads: int | None = None,
                 restoration: RestorationOptions | None = None):  # fmt: skip
        self.device = pick_device(device)
        self.restoration = restoration if restoration is not None else bundle_restoration(bundle)
        self.threads = configure_threads(threads) if self.device.type == "cpu" else torch.get_num_threads()
        self.bundle = bundle
        for module in (bundle.vae, bundle.mask, bundle.residual, bundle.length):
            module.to(self.device).eval()
        norm = bundle.normalizer
        self.normalizer = type(norm)(norm.mean.to(self.device), norm.std.to(self.device))
        self.model_id = bundle.model_id
        self.sampling = bundle_sampling(bundle)  # what a request without options gets
        self.max_frames = min(bundle.max_frames, round(DURATION_RANGE_S.high * FPS))
        # Precision on CUDA: bfloat16 autocast for the two transformers only where the GPU has bf16 natively
        # (emulated bf16, T4 and older, is slower than float32); the decoder and the restoration run in float32.
        # TF32 matmuls stay off (PyTorch's default, set here so that nothing else in the process turns them on):
        # MRO's exact bone lengths are matrix products, which TF32's 10-bit mantissa would leave ~1e-3 off.
        # cuDNN convolutions (the decoder, the pinned feet's smoothing) keep PyTorch's default, TF32 allowed.
        self.autocast = self.device.type == "cuda" and torch.cuda.is_bf16_supported(including_emulation=False)
        if self.device.type == "cuda":
            torch.backends.cuda.matmul.allow_tf32 = False

    @classmethod
    def from_bundle(cls, path: str | Path, device: str | None = None, threads: int | None = None,
                    restoration: RestorationOptions | None = None) -> Pipeline:  # fmt: skip
        return cls(load_bundle(path, device=pick_device(device)), device=device, threads=threads,
                   restoration=restoration)  # fmt: skip

    def generate(
        self,
        requests: Sequence[GenerationRequest],
        on_stage: Callable[[str], None] | None = None,
        should_cancel: Callable[[int], bool] | None = None,
    ) -> list[GenerationResult | Exception]:
        """One result per request, in order. A bad or cancelled request yields an exception in its slot
        (RequestError, or RequestCancelledError when should_cancel(i) is True) and never fails the batch.
        on_stage(name) is called as each batch stage starts; should_cancel(i) is checked between stages."""
        start = time.perf_counter()
        results: list[GenerationResult | Exception | None] = [None] * len(requests)
        rows: list[int] = []
        for i, request in enumerate(requests):
            errors = validate_request(request, self.max_frames)
            if errors:
                results[i] = RequestError(errors)
            else:
                rows.append(i)
        if rows:
            try:
                chosen = [requests[i] for i in rows]
                chosen = [r if r.sampling is not None else replace(r, sampling=self.sampling) for r in chosen]
                batch = _Batch(rows, chosen, self.bundle.mask.num_tokens, self.device)
                self._run(batch, results, on_stage, should_cancel, start)
            except Exception as exc:  # a failure of the batch itself (e.g. out of memory) fails its requests only
                for i in rows:
                    if results[i] is None:
                        results[i] = exc
        return results  # type: ignore[return-value]

    @torch.inference_mode()
    def _run(
        self,
        batch: _Batch,
        results: list[GenerationResult | Exception | None],
        on_stage: Callable[[str], None] | None,
        should_cancel: Callable[[int], bool] | None,
        start: float,
    ) -> None:
        timings: dict[str, float] = {}
        for name in PIPELINE_STAGES:
            if should_cancel is not None:
                keep = [k for k, i in enumerate(batch.rows) if not should_cancel(i)]
                for k, i in enumerate(batch.rows):
                    if k not in keep:
                        results[i] = RequestCancelledError(f"request {i} was cancelled before stage {name!r}")
                batch.select(keep)
                if not len(batch):
                    return
            if on_stage is not None:
                on_stage(name)
            t = time.perf_counter()
            getattr(self, f"_{name}_stage")(batch)
            timings[name] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - start
        for k, i in enumerate(batch.rows):
            features = batch.features[k]
            results[i] = GenerationResult(
                positions=batch.positions[k].cpu().numpy(),
                frames=batch.frames[k],
                duration_s=batch.frames[k] / FPS,
                seed=batch.seeds[k],
                timings=dict(timings),
                model_id=self.model_id,
                features=features.float().cpu().numpy(),
                tokens=batch.ids[k, : batch.tokens[k]].cpu().numpy(),
            )

    # ---- the stages: each reads and writes the batch ----

    def _text_stage(self, batch: _Batch) -> None:
        unique = sorted(set(batch.texts))
        row = [unique.index(s) for s in batch.texts]
        table = self.bundle.text_encoder.encode(unique).to(self.device, torch.float32)  # (U, D)
        batch.text = table[torch.tensor(row, device=self.device)]
        if self.bundle.mask.config.word_attention:
            words = self.bundle.text_encoder.encode_words(unique)
            batch.words, batch.words_valid = (t.to(self.device) for t in pad_words([words[u] for u in row]))

    def _length_stage(self, batch: _Batch) -> None:
        """Frames per row: round(duration × 20), or 4 × a token count sampled by the length estimator."""
        need = [k for k, d in enumerate(batch.durations) if d is None]
        sampled = iter([])
        if need:
            counts = self.bundle.length.sample(
                batch.text[need],
                [batch.generators[k] for k in need],
                min_tokens=math.ceil(DURATION_RANGE_S.low * FPS / 4),
            )
            sampled = iter(counts.tolist())
        batch.frames = [
            min(4 * next(sampled), self.max_frames) if d is None else round(d * FPS) for d in batch.durations
        ]
        batch.tokens = [math.ceil(f / 4) for f in batch.frames]

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.autocast)

    def _mask_stage(self, batch: _Batch) -> None:
        """Iterative masked decoding of layer 0 (MoMask's `generate`): at step t of S a row re-masks its
        round(cos(πt/(2(S−1))) · n) least confident tokens (at least 1) and re-samples them; a token not
        re-masked in a step is kept for good. Rows with fewer steps than the batch maximum sit out the rest."""
        model, dev = self.bundle.mask, self.device
        valid = batch.valid(dev)
        B, N = valid.shape
        n = torch.tensor(batch.tokens, dtype=torch.float32)
        ids = torch.full((B, N), model.mask_id, device=dev).masked_fill(~valid, model.pad_id)
        scores = torch.zeros(B, N, device=dev).masked_fill(~valid, 1e5)  # low score = re-mask first
        for t in range(max(batch.steps)):
            progress = torch.tensor([t / (s - 1) if s > 1 else 0.0 for s in batch.steps])
            n_mask = (cosine_schedule(progress) * n).round().clamp(min=1)
            n_mask = torch.where(torch.tensor(batch.steps) > t, n_mask, 0.0).to(dev)
            rank = scores.argsort(dim=1, stable=True).argsort(dim=1)
            is_mask = rank < n_mask[:, None]  # (B, N); never a padded position (score 1e5, ranked last)
            ids = ids.masked_fill(is_mask, model.mask_id)
            with self._autocast():
                logits = model.guided_logits(ids, batch.text, valid, batch.guidance_mask, batch.words,
                                             batch.words_valid).float()  # fmt: skip
            pred = batch.sample(logits, is_mask)  # (M,) only the masked positions are sampled
            ids[is_mask] = pred
            picked = logits[is_mask]  # (M, K)
            confidence = (picked.gather(-1, pred[:, None])[:, 0] - picked.logsumexp(-1)).exp()  # softmax prob
            scores = torch.full_like(scores, 1e5)
            scores[is_mask] = confidence
        batch.ids = ids[..., None]  # (B, N, 1)

    def _residual_stage(self, batch: _Batch) -> None:
        """Layers 1..Q−1, one CFG pass each, conditioned on the sum of the layers below."""
        model, dev = self.bundle.residual, self.device
        valid = batch.valid(dev)
        B, N = valid.shape
        ids = torch.full((B, N, model.num_quantizers), model.pad_id, device=dev)
        ids[..., 0] = batch.ids[..., 0].masked_fill(~valid, model.pad_id)
        for j in range(1, model.num_quantizers):
            layer = torch.full((B,), j, device=dev)
            with self._autocast():
                logits = model.guided_logits(ids, layer, batch.text, valid, batch.guidance_res).float()
            layer_ids = torch.full((B, N), model.pad_id, device=dev)
            layer_ids[valid] = batch.sample(logits, valid)
            ids[..., j] = layer_ids
        batch.ids = ids

    def _decode_stage(self, batch: _Batch) -> None:
        """SR-VAE decoder on each row's own skeleton, one call per token count (no padding in time), then
        denormalised and cropped to the exact frame count."""
        batch.features = [torch.empty(0)] * len(batch)
        for n in sorted(set(batch.tokens)):
            group = [k for k, m in enumerate(batch.tokens) if m == n]
            index = torch.tensor(group, device=self.device)
            out = self.bundle.vae.decode(batch.ids[index, :n], batch.skeletons[index])  # (G, 4n, 22, 21)
            out = self.normalizer.denormalize(out.float())
            for g, k in enumerate(group):
                batch.features[k] = out[g, : batch.frames[k]]

    def _restore_stage(self, batch: _Batch) -> None:
        """`restoration.restore` on the whole batch (MRO to the exact bone lengths, floor contact, foot pinning),
        each clip padded in time with its last frame and masked by its real frame count, then cropped."""
        longest = max(batch.frames)
        padded = torch.zeros((len(batch), longest) + batch.features[0].shape[1:], device=self.device)
        for k, f in enumerate(batch.features):
            padded[k, : f.shape[0]], padded[k, f.shape[0] :] = f, f[-1]
        positions = restore(padded, batch.bone_lengths, batch.frames, self.restoration)  # (B, T, 22, 3)
        batch.positions = [positions[k, :f] for k, f in enumerate(batch.frames)]
