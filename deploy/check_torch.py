"""Fail an image build whose torch does not fit the wheel index it was asked for (run in both Dockerfiles):

    python deploy/check_torch.py "${TORCH_INDEX_URL}"

A CUDA image must hold a CUDA build of torch (torch.version.cuda set). Without this check, a mistyped index, or
pip falling back to PyPI's wheel, gives an image that builds, starts and then serves on the CPU of a GPU node.
Only the CPU index (…/whl/cpu) may give a CPU build. Exit status 1 names what was found."""

from __future__ import annotations

import sys

import torch


def check(index_url: str) -> str | None:
    """None when the installed torch fits `index_url`, else the reason it does not."""
    wants_cuda = not index_url.rstrip("/").endswith("/cpu")
    if wants_cuda and not torch.version.cuda:
        return f"torch {torch.__version__} from {index_url} is not a CUDA build (torch.version.cuda is None)"
    return None


if __name__ == "__main__":
    problem = check(sys.argv[1])
    if problem:
        sys.exit(f"check_torch: {problem}")
    print(f"check_torch: torch {torch.__version__}, CUDA {torch.version.cuda}")
