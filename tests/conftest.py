"""Shared fixtures. The tiny dataset is built from a dozen real corpus clips by the same code as the full
build (`omniskel data build`), once per test session."""

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
CORPUS = SHARED / "data" / "bandai" / "bandai_bvh.tar.xz"
DATA_CONFIG = ROOT / "configs" / "data" / "bandai.yaml"

TINY_CLIPS = [
    # train (part 2)
    "dataset-2_walk_normal_001.bvh",
    "dataset-2_walk_exhausted_002.bvh",
    "dataset-2_run_active_001.bvh",
    "dataset-2_wave-right-hand_normal_001.bvh",
    "dataset-2_wave-left-hand_youthful_002.bvh",
    "dataset-2_raise-up-both-hands_elderly_001.bvh",
    "dataset-2_walk-turn-left_feminine_001.bvh",
    # val (part 2, ids 5, 25, 45, ...)
    "dataset-2_walk_normal_005.bvh",
    # test (part 2, ids that are multiples of 10)
    "dataset-2_walk_normal_010.bvh",
    "dataset-2_wave-right-hand_normal_010.bvh",
    "dataset-2_run_active_010.bvh",
    # test1 (part 1)
    "dataset-1_bow_sad_001.bvh",
    "dataset-1_walk_normal_001.bvh",
]


@pytest.fixture(scope="session", autouse=True)
def service_data_dir(tmp_path_factory) -> Iterator[Path]:
    """Servers started by tests (in process or as subprocesses) keep their job store in a fresh directory."""
    path = tmp_path_factory.mktemp("omniskel-data")
    previous = os.environ.get("OMNISKEL_DATA_DIR")
    os.environ["OMNISKEL_DATA_DIR"] = str(path)
    yield path
    if previous is None:
        os.environ.pop("OMNISKEL_DATA_DIR", None)
    else:
        os.environ["OMNISKEL_DATA_DIR"] = previous


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A built SkeleMotion dataset of TINY_CLIPS (train/val/test/test1 splits), as a folder."""
    from omniskel.model.dataset.build import build_dataset

    out = tmp_path_factory.mktemp("skelemotion_tiny")
    build_dataset(DATA_CONFIG, out, source=CORPUS, members=TINY_CLIPS, progress=False)
    return out


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch intra-op thread for a module (`pytestmark = pytest.mark.usefixtures("one_torch_thread")`):
    on a shared 2-core machine, small ops with two contending threads run many times slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def evaluator_dir(tiny_dataset, tmp_path_factory) -> Path:
    """The tiny evaluator (configs/evaluator/tiny.yaml, hashed words) trained on the tiny dataset: the eval
    jobs' judge in tests."""
    from omniskel.model.text_encoder import HashTextEncoder
    from omniskel.model.train.evaluator import train_evaluator

    out = tmp_path_factory.mktemp("evaluator")
    return train_evaluator(ROOT / "configs/evaluator/tiny.yaml", tiny_dataset, out, text_encoder=HashTextEncoder(32))


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory) -> Path:
    """A random tiny bundle (seed 3): untrained weights of the real shapes, for the code paths around them."""
    from omniskel.model.bundle import make_random_bundle

    path = tmp_path_factory.mktemp("bundle")
    make_random_bundle(path, size="tiny", seed=3)
    return path
