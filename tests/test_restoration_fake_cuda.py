"""The served restoration and the feature functions on a fake CUDA device (tests/fake_cuda.py): every tensor
they make must be on their inputs' device and dtype, and no step may read device data on the host (a sync on a
GPU). Inputs are data-free fake tensors, so these check devices, dtypes and shapes; the CPU tests check values."""

import pytest
import torch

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
    with fake_cuda():
        features = torch.randn(3, 40, 22, 21, device="cuda")
        lengths = torch.rand(3, 22, device="cuda")
        on_cuda(restore(features, lengths, [40, 12, 31], options), (3, 40, 22, 3))


def test_the_feature_functions_run_on_cuda_tensors():
    with fake_cuda():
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
    with fake_cuda():
        features = torch.randn(2, 20, 22, 21, device="cuda", dtype=torch.float64)
        lengths = torch.rand(2, 22, device="cuda", dtype=torch.float64)
        on_cuda(canonical_offsets(lengths), (2, 22, 3), torch.float64)
        on_cuda(restore(features, lengths, [20, 15]), (2, 20, 22, 3), torch.float64)
