"""A fake CUDA device on a CPU-only machine, for tests that catch device mistakes without a GPU.

Inside `fake_cuda()`, tensors made with device="cuda" (or moved there with .to / .cuda, modules included) are
FakeTensors: they carry device, shape and dtype but no data. An op that mixes one with a CPU tensor of more
than zero dimensions raises FakeTensorDeviceMismatchError, as it would on a real GPU; 0-dim CPU tensors mix
with CUDA ones, as on a real GPU. What it cannot do:
- read data: .item(), .tolist(), nonzero, boolean-mask indexing and printing raise DataDependentOutputException
  (on a GPU those are host syncs, so code that avoids them is also faster there);
- autograd: recording a graph on a fake CUDA tensor aborts the whole process on a CPU-only build (the autograd
  engine asks for the CUDA device guard), so the context runs under torch.no_grad() and training steps are
  checked up to their loss.
A CPU-only torch refuses Tensor.to("cuda") even on fake tensors (its device guard needs the CUDA hooks), so a
TorchFunctionMode answers moves to CUDA with a fake tensor of the same shape and the asked dtype."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch
from torch._subclasses.fake_tensor import FakeTensorMode
from torch.overrides import TorchFunctionMode

CUDA = torch.device("cuda", 0)


def _target(args: tuple[Any, ...], kwargs: dict[str, Any]) -> tuple[torch.device | None, torch.dtype | None]:
    """The device and dtype that a Tensor.to(...) call asks for (None where it leaves them as they are)."""
    device, dtype = None, None
    for arg in (*args, *kwargs.values()):
        if isinstance(arg, torch.Tensor):
            device, dtype = arg.device, arg.dtype
        elif isinstance(arg, torch.dtype):
            dtype = arg
        elif isinstance(arg, (str, torch.device, int)) and not isinstance(arg, bool):
            device = torch.device(arg) if not isinstance(arg, int) else torch.device("cuda", arg)
    return device, dtype


class _MovesToCuda(TorchFunctionMode):
    def __init__(self, fake_mode: FakeTensorMode):
        super().__init__()
        self.fake_mode = fake_mode

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        if func is torch.Tensor.cuda or func is torch.Tensor.to:
            source = args[0]
            device, dtype = (CUDA, None) if func is torch.Tensor.cuda else _target(args[1:], kwargs)
            if device is not None and device.type == "cuda":
                dtype = dtype or source.dtype
                if source.device.type == "cuda" and dtype == source.dtype:
                    return source
                meta = torch.empty_strided(source.shape, source.stride(), dtype=dtype, device="meta")
                return self.fake_mode.fake_tensor_converter.from_meta_and_device(self.fake_mode, meta, CUDA)
        return func(*args, **kwargs)


@contextlib.contextmanager
def fake_cuda() -> Iterator[FakeTensorMode]:
    """Run the body with a fake CUDA device (see the module docstring for what it catches and cannot run)."""
    fake_mode = FakeTensorMode(allow_non_fake_inputs=True)
    with torch.no_grad(), fake_mode, _MovesToCuda(fake_mode):
        yield fake_mode
