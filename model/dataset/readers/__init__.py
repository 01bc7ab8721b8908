"""Source readers: one module per corpus format, each turning a folder (or tarball) into `Clip`s.

    for clip in READERS["humanml3d"](Path("HumanML3D")):
        clip.positions   # (T, 22, 3) canonical joints, metres, Y up, 20 fps
        clip.label, clip.captions, clip.split

A reader raises SourceError (one line: the file and what is wrong) for a file it cannot read.
"""

from .asf_amc import read_asf_amc
from .bvh_folder import read_bvh_folder
from .clip import FPS, Clip, SourceError
from .deepmimic import read_deepmimic
from .humanml3d import read_humanml3d
from .poselib import read_poselib

READERS = {
    "asf_amc": read_asf_amc,
    "bvh": read_bvh_folder,
    "deepmimic": read_deepmimic,
    "humanml3d": read_humanml3d,
    "poselib": read_poselib,  # AMP / ASE clips (IsaacGymEnvs, nv-tlabs/ASE), re-saved as .npz + .json
}

__all__ = ["FPS", "READERS", "Clip", "SourceError"]
