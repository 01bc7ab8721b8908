"""The served restoration and the feature functions on a fake CUDA device (tests/fake_cuda.py): every tensor
they make must be on their inputs' device and dtype, and no step may read device data on the host (a sync on a
GPU). Inputs are data-free fake tensors, so these check devices, dtypes and shapes; the CPU tests check values."""

import contextlib
from collections.abc import Iterator

import pytest
import torch
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_map

from omniskel.model import mro
from omniskel.model.features import (
    _gaussian_smooth,
    canonical_offsets,
    facing_rotation,
    motion_features,
    positions_from_features,
    skeleton_features,
)
from omniskel.model.restoration import RestorationOptions, restore, smooth_in_time
from tests.fake_cuda import fake_cuda

pytestmark = pytest.mark.fake_cuda
CUDA = torch.device("cuda", 0)
CONVOLUTIONS = (torch.conv1d, torch.conv2d, torch.conv_transpose1d)


class _OnMetaForCuda(TorchFunctionMode):
    """What tests/fake_cuda.py lacks for this code, in two parts.
    - A CPU-only torch refuses some calls on fake CUDA tensors because their device guard needs the CUDA hooks
      (Python indexing x[...] and x[...] = v, Tensor.new_tensor). This mode runs such a call again on meta
      tensors of the same shapes and answers with fake CUDA tensors (a write only checks its shapes: fake
      tensors hold no data), after checking that the call's tensors of more than zero dimensions are on CUDA.
      Index tensors may be on the CPU, as on a GPU; a written value may not (stricter than a GPU, which copies it).
    - FakeTensor's convolutions do not check devices (a CPU kernel on a CUDA input passes), where a GPU raises:
      this mode checks them first."""

    def __init__(self, fake_mode):
        super().__init__()
        self.fake_mode = fake_mode

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        if func in CONVOLUTIONS:
            devices = {t.device.type for t in (*args, *kwargs.values()) if isinstance(t, torch.Tensor)}
            if len(devices) > 1:
                raise RuntimeError(f"{func.__name__}: input and weight on different devices: {sorted(devices)}")
        try:
            return func(*args, **kwargs)
        except RuntimeError as exc:
            if "not linked with support for cuda" not in str(exc):
                raise
        indexing = func is torch.Tensor.__getitem__ or func is torch.Tensor.__setitem__
        checked = [args[0], *args[2:]] if indexing else [*args, *kwargs.values()]
        devices = {t.device.type for t in checked if isinstance(t, torch.Tensor) and t.dim()}
        if devices != {"cuda"}:
            raise RuntimeError(f"{func.__name__}: tensors on {sorted(devices)}, expected all on cuda")
        out = func(*tree_map(self._meta, args), **tree_map(self._meta, kwargs))
        return tree_map(self._fake_cuda, out)

    @staticmethod
    def _meta(x):
        if isinstance(x, torch.Tensor):
            return torch.empty_strided(x.shape, x.stride(), dtype=x.dtype, device="meta")
        return x

    def _fake_cuda(self, x):
        if isinstance(x, torch.Tensor):
            return self.fake_mode.fake_tensor_converter.from_meta_and_device(self.fake_mode, x, CUDA)
        return x


@contextlib.contextmanager
def fake_cuda_with_indexing() -> Iterator[None]:
    """`tests.fake_cuda.fake_cuda`, plus the calls a CPU-only torch refuses on fake CUDA tensors (`_OnMetaForCuda`)."""
    with fake_cuda() as fake_mode, _OnMetaForCuda(fake_mode):
        yield


@pytest.fixture(autouse=True)
def fresh_mro_operators():
    """MRO caches its matrices per device; a fake CUDA tensor must not outlive its fake mode in that cache."""
    mro._operators.cache_clear()
    yield
    mro._operators.cache_clear()


def on_cuda(t: torch.Tensor, shape: tuple[int, ...], dtype: torch.dtype = torch.float32) -> None:
    assert (t.device.type, tuple(t.shape), t.dtype) == ("cuda", shape, dtype)


OPTIONS = {
    "served": RestorationOptions(),
    "half-unpinned": RestorationOptions(False, 0.5),
    "plain-mro": RestorationOptions(True, 0.0),
}


@pytest.mark.parametrize("options", OPTIONS.values(), ids=OPTIONS.keys())
def test_the_served_restoration_runs_on_cuda_tensors(options):
    """`restore` on a padded batch on CUDA: MRO (and its degenerate-bone fallback, selected on the device), the
    rotation-based directions, floor contact, foot pinning with its smoothing."""
    with fake_cuda_with_indexing():
        features = torch.randn(3, 40, 22, 21, device="cuda")
        lengths = torch.rand(3, 22, device="cuda")
        on_cuda(restore(features, lengths, [40, 12, 31], options), (3, 40, 22, 3))


def test_the_feature_functions_run_on_cuda_tensors():
    with fake_cuda_with_indexing():
        lengths = torch.rand(2, 22, device="cuda")
        on_cuda(canonical_offsets(lengths), (2, 22, 3))
        on_cuda(skeleton_features(lengths), (2, 22, 11))
        features = torch.randn(2, 30, 22, 21, device="cuda")
        on_cuda(positions_from_features(features), (2, 30, 22, 3))
        path = torch.randn(2, 30, 6, device="cuda")
        on_cuda(_gaussian_smooth(path, 2.0), (2, 30, 6))
        on_cuda(smooth_in_time(path, 2.0, [30, 9]), (2, 30, 6))
        positions = torch.randn(2, 30, 22, 3, device="cuda")
        on_cuda(facing_rotation(positions), (2, 30, 4))
        on_cuda(motion_features(positions, lengths), (2, 29, 22, 21))


def test_float64_inputs_stay_float64():
    with fake_cuda_with_indexing():
        features = torch.randn(2, 20, 22, 21, device="cuda", dtype=torch.float64)
        lengths = torch.rand(2, 22, device="cuda", dtype=torch.float64)
        on_cuda(canonical_offsets(lengths), (2, 22, 3), torch.float64)
        on_cuda(restore(features, lengths, [20, 15]), (2, 20, 22, 3), torch.float64)
