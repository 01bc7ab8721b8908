"""Users' rig files: read (BVH, glTF/VRM, USD) into one `UserRig`, mapped onto the canonical joints, reported.

    report = inspect_rig(data, "glb", joint_map=None)   # or read_rig_file(path) + understand_rig(rig, data)
    report.to_json()    # rig_id, format, mapping, extra_joints, bone_lengths, units, up_axis, rest_pose, warnings
    report.skeleton     # the canonical Skeleton with the rig's bone lengths and rest directions
    motion = animate_rig(report, build_rig(clip, fps))   # the solved motion on the user's own joints
    write_on_rig(motion, data, "glb")                     # bvh, or the user's own glTF with one animation more

Errors: RigFileError (code invalid_rig_file) for a file that cannot be read, UnmappableRigError (code
unmappable_rig) for a rig that is no humanoid biped or a joint_map that cannot be used; both InvalidInputError.
`map_rig` (mapping.py) is the one "rig → canonical joints" function, for mocap corpora too.
"""

from .animate import RigMotion, animate_rig
from .mapping import RigMapping, canonical_positions, map_rig
from .read import RIG_FORMATS, format_of, read_rig, read_rig_file
from .report import RigReport, inspect_rig, rig_id, understand_rig
from .rig import MAX_FILE_BYTES, MAX_JOINTS, RigFileError, UnmappableRigError, UserRig
from .write import write_on_rig

__all__ = [
           "MAX_FILE_BYTES",
           "MAX_JOINTS",
           "RIG_FORMATS",
           "RigFileError",
           "RigMapping",
           "RigMotion",
           "RigReport",
           "UnmappableRigError",
           "UserRig",
           "animate_rig",
           "canonical_positions",
           "format_of",
           "inspect_rig",
           "map_rig",
           "read_rig",
           "read_rig_file",
           "rig_id",
           "understand_rig",
           "write_on_rig",
]  # fmt: skip
