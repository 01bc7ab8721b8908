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

A CPU-only torch refuses some calls on fake CUDA tensors before fake dispatch sees them, with "PyTorch is not
linked with support for cuda devices": moves (`.to("cuda")`, `.cuda()`), Python indexing and assignment, `~x`,
`new_tensor`, `copy_`, convolutions (they take a CUDA device guard or ask for the CUDA backend). A TorchFunctionMode
answers those with the shape and dtype the meta device gives, wrapped as a fake CUDA tensor. It keeps the device
check that CUDA makes: every tensor argument of more than zero dimensions must be on CUDA, except the indices
and values of indexing and the source of a copy, which CUDA also takes from the CPU."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch
from torch._subclasses.fake_tensor import FakeTensorDeviceMismatchError, FakeTensorMode
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten, tree_map

CUDA = torch.device("cuda", 0)
_NO_CUDA = "not linked with support for cuda devices"
_INDEXING = (torch.Tensor.__getitem__, torch.Tensor.__setitem__)
_COPIES = (torch.Tensor.copy_,)  # CUDA copies from any device: only the destination is checked
# Fake dispatch lets a CPU weight through a convolution of a CUDA input; CUDA refuses it, so these are checked first.
_CONVOLUTIONS = (torch.conv1d, torch.conv2d, torch.conv3d, torch.conv_transpose1d, torch.conv_transpose2d)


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


def _meta(value: Any) -> Any:
    if not isinstance(value, torch.Tensor):
        return value
    return torch.empty_strided(value.shape, value.stride(), dtype=value.dtype, device="meta")


class _CudaCallsOnMeta(TorchFunctionMode):
    def __init__(self, fake_mode: FakeTensorMode):
        super().__init__()
        self.fake_mode = fake_mode

    def _fake(self, meta: torch.Tensor) -> torch.Tensor:
        return self.fake_mode.fake_tensor_converter.from_meta_and_device(self.fake_mode, meta, CUDA)

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        if func is torch.Tensor.cuda or func is torch.Tensor.to:
            source = args[0]
            device, dtype = (CUDA, None) if func is torch.Tensor.cuda else _target(args[1:], kwargs)
            if device is not None and device.type == "cuda":
                dtype = dtype or source.dtype
                if source.device.type == "cuda" and dtype == source.dtype:
                    return source
                return self._fake(_meta(source).to(dtype))
        if func in _CONVOLUTIONS:
            self._check_devices(func, args, kwargs)
        try:
            return func(*args, **kwargs)
        except RuntimeError as exc:
            if _NO_CUDA not in str(exc):
                raise
        return self._on_meta(func, args, kwargs)

    @staticmethod
    def _check_devices(func, args, kwargs) -> None:  # type: ignore[no-untyped-def]
        """The device check a GPU makes: tensor arguments of more than 0 dimensions on CUDA (for indexing: self)."""
        checked = args[:1] if func in _INDEXING or func in _COPIES else (*args, *kwargs.values())
        for t in tree_flatten(checked)[0]:
            if isinstance(t, torch.Tensor) and t.device.type != "cuda" and t.dim() > 0:
                raise FakeTensorDeviceMismatchError(func, CUDA, t.device)

    def _on_meta(self, func, args, kwargs):  # type: ignore[no-untyped-def]
        """`func` on the meta device, after the device check a GPU would make."""
        self._check_devices(func, args, kwargs)
        if func is torch.Tensor.new_tensor:
            return torch.tensor(args[1], dtype=kwargs.get("dtype", args[0].dtype), device=args[0].device)
        if func is torch.Tensor.__setitem__:
            _meta(args[0])[tree_map(_meta, args[1])] = tree_map(_meta, args[2])  # the shape check; no data
            return None
        out = func(*tree_map(_meta, args), **tree_map(_meta, kwargs))
        if func.__name__.endswith("_") and not func.__name__.startswith("__"):  # in place (add_): shapes unchanged
            return args[0]
        return tree_map(lambda t: self._fake(t) if isinstance(t, torch.Tensor) else t, out)


@contextlib.contextmanager
def fake_cuda() -> Iterator[FakeTensorMode]:
    """Run the body with a fake CUDA device (see the module docstring for what it catches and cannot run)."""
    fake_mode = FakeTensorMode(allow_non_fake_inputs=True)
    with torch.no_grad(), fake_mode, _CudaCallsOnMeta(fake_mode):
        yield fake_mode
