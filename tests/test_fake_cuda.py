"""The fake CUDA device itself: it must catch a CPU tensor mixed into CUDA work and let device-clean code run."""

import pytest
import torch
from torch._subclasses.fake_tensor import DataDependentOutputException, FakeTensorDeviceMismatchError

from tests.fake_cuda import fake_cuda

pytestmark = pytest.mark.fake_cuda


def test_a_cpu_constant_mixed_into_cuda_work_is_caught():
    weights = torch.tensor([1.0, 2.0, 3.0])  # a module-level constant, as a device mistake would use it
    with fake_cuda(), pytest.raises(FakeTensorDeviceMismatchError):
        torch.ones(4, 3, device="cuda") * weights


def test_device_clean_code_runs_and_modules_move():
    net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.LayerNorm(8))
    with fake_cuda():
        x = torch.ones(4, 3, device="cuda")
        net = net.to("cuda")
        y = net(x) * torch.tensor(2.0) + torch.arange(8, device=x.device)  # a 0-dim CPU tensor mixes, as on CUDA
        assert y.device.type == "cuda" and y.shape == (4, 8)
        assert torch.zeros(3).to(x).device.type == "cuda"
        assert x.to(torch.float16).dtype == torch.float16


def test_reading_data_is_refused():
    with fake_cuda(), pytest.raises(DataDependentOutputException):
        torch.ones(3, device="cuda").sum().item()


def test_indexing_convolution_and_invert_run_and_still_check_devices():
    conv = torch.nn.Conv1d(3, 5, kernel_size=3, padding=1)
    with fake_cuda():
        x = torch.ones(2, 3, 8, device="cuda")
        assert x[:, 0].shape == (2, 8) and x[..., torch.tensor([0, 2])].shape == (2, 3, 2)
        x[:, 0] = 1.0
        assert (~(x > 0)).device.type == "cuda"
        assert conv.to("cuda")(x).shape == (2, 5, 8)
        with pytest.raises(FakeTensorDeviceMismatchError):
            torch.nn.functional.conv1d(x, torch.ones(5, 3, 3))  # CPU weights on CUDA input
