"""The Bandai Namco Research Motion Dataset: its BVH tarball, labels and splits from the file names.

dataset-<part>_<content>_<style>_<id>.bvh → label = content, style, and the corpus README's splits:
test = part 2 ids that are multiples of 10; test1 = all of part 1; val = part 2 ids 5, 25, 45, … (5 % of
train, what training runs validate on, so `test` stays unseen until the evaluation); train the rest.
Joints through the rig's joint map (joint_maps/bandai.json): the rig has one spine joint fewer.

Reading is split in two so that a process pool parses the files: `bandai_items` (name, BVH text) in tarball
order, `read_bandai_item` one of them → its Clip.
"""

from __future__ import annotations

import re
import tarfile
from collections.abc import Iterator
from pathlib import Path

from ...bvh import parse_bvh
from ...rig import canonical_positions
from ..sanity import clip_problem, rig_bones
from ..sources import UNIT_SCALE, load_joint_map
from ..standardize import resample
from .clip import FPS, Clip, SourceError

CORPUS_CLIPS = 3076
NAME = re.compile(r"dataset-(?P<part>\d)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<id>\d+)\.bvh$")


def split_of(part: int, clip_id: int) -> str:
    if part == 1:
        return "test1"
    if clip_id % 10 == 0:
        return "test"
    return "val" if clip_id % 20 == 5 else "train"


def bandai_items(tarball: Path, members: list[str] | None = None) -> Iterator[tuple[str, str]]:
    """(file name, BVH text) of the corpus clips (only `members`, if given), in tarball order."""
    try:
        with tarfile.open(tarball, "r:xz") as tar:
            for m in tar:
                name = Path(m.name).name
                if m.isfile() and NAME.search(m.name) and (members is None or name in members):
                    yield name, tar.extractfile(m).read().decode()  # type: ignore[union-attr]
    except (OSError, tarfile.TarError, EOFError) as e:
        raise SourceError(tarball, f"not a readable .tar.xz ({e})") from None


def read_bandai_item(item: tuple[str, str], joint_map: str = "bandai") -> Clip:
    name, text = item
    match = NAME.search(name)
    assert match is not None
    motion = parse_bvh(text)
    rig = load_joint_map(joint_map)
    world = motion.world_positions(UNIT_SCALE[rig.units])
    native = canonical_positions(rig.entries, motion.names, world)
    return Clip(
        name=name,
        positions=resample(native, motion.fps, FPS),
        label=match["content"],
        style=match["style"],
        split=split_of(int(match["part"]), int(match["id"])),
        problem=clip_problem(
            native, motion.fps, (world, rig_bones(rig.entries, motion.names, [j.parent for j in motion.joints]))
        ),
    )
