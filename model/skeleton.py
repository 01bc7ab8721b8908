"""The skeleton contract: the canonical 22-joint topology and the skeleton JSON every entry point accepts.

Frame: Y up, the character faces +Z at frame 0, its left is +X, metres. The topology is HumanML3D's, so
HumanML3D-derived data and tools fit. A bone is named by its child joint (21 bones).

Every entry point (CLI, REST, gRPC, dataset) turns user input into a `Skeleton` with `resolve_skeleton`,
which either succeeds or raises `SkeletonError` listing every offending field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import InvalidInputError

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
BONE_NAMES: tuple[str, ...] = JOINT_NAMES[1:]
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

# Joints used by features and metrics (HumanML3D's choices).
FOOT_JOINTS = (7, 10, 8, 11)  # left ankle, left foot, right ankle, right foot: the foot-contact joints
FACING_JOINTS = (2, 1, 17, 16)  # right hip, left hip, right shoulder, left shoulder: define "forward"


def _mirror_index(name: str) -> int:
    swapped = name.replace("left_", "@").replace("right_", "left_").replace("@", "right_")
    return JOINT_INDEX[swapped]


MIRROR_PERMUTATION: tuple[int, ...] = tuple(_mirror_index(n) for n in JOINT_NAMES)  # left ↔ right


def _depths() -> tuple[int, ...]:
    depth = [0] * NUM_JOINTS
    for j in range(1, NUM_JOINTS):
        depth[j] = depth[PARENTS[j]] + 1
    return tuple(depth)


DEPTHS = _depths()
# Joints grouped by depth, root first: MRO and forward kinematics loop over these levels, not over joints.
DEPTH_LEVELS: tuple[tuple[int, ...], ...] = tuple(
    tuple(j for j in range(NUM_JOINTS) if DEPTHS[j] == d) for d in range(max(DEPTHS) + 1)
)
CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS)
)

# Default rest pose, a T-pose: unit direction of each bone (parent → child) in the rest frame. Arms out
# along ±X, legs straight down, feet along +Z, spine, neck and head up. The two branching joints keep the
# geometry measured on the Bandai corpus (standing frames, 47 "normal" clips, facing frame): the hips sit
# lateral and ~20° below the pelvis, the collars start ~68° above spine3. Matching that geometry keeps the
# rig's fit error small where a joint has several children (see model/kinematics.py).
_HIP = (0.946, -0.325, 0.0)
_COLLAR = (0.371, 0.929, 0.0)
REST_DIRECTIONS = np.array(
    [
        (0.0, 0.0, 0.0),  # pelvis (root: no bone)
        _HIP, (-_HIP[0], _HIP[1], 0.0),  # left_hip, right_hip
        (0.0, 1.0, 0.0),  # spine1
        (0.0, -1.0, 0.0), (0.0, -1.0, 0.0),  # knees
        (0.0, 1.0, 0.0),  # spine2
        (0.0, -1.0, 0.0), (0.0, -1.0, 0.0),  # ankles
        (0.0, 1.0, 0.0),  # spine3
        (0.0, 0.0, 1.0), (0.0, 0.0, 1.0),  # feet (ankle → toe)
        (0.0, 1.0, 0.0),  # neck
        _COLLAR, (-_COLLAR[0], _COLLAR[1], 0.0),  # collars
        (0.0, 1.0, 0.0),  # head
        (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0),  # shoulders (collar → upper arm)
        (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0),  # elbows
        (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0),  # wrists
    ]
)  # fmt: skip
REST_DIRECTIONS /= np.maximum(np.linalg.norm(REST_DIRECTIONS, axis=1, keepdims=True), 1e-12)

MAX_BONE_M = 1.5
HEIGHT_RANGE_M = (0.3, 3.0)
OFFSET_LENGTH_TOLERANCE = 0.01  # an offset may disagree with a given bone length by at most 1 %
PRESETS_FILE = Path(__file__).with_name("presets.json")


@dataclass(frozen=True)
class Skeleton:
    """A resolved, valid skeleton in metres: the only skeleton type the method code sees."""

    offsets: np.ndarray  # (22, 3) rest offsets parent → child in the rest frame; row 0 is zero
    name: str = "custom"

    @property
    def bone_lengths(self) -> np.ndarray:
        """(22,) length of the bone ending at each joint; 0 for the root."""
        return np.linalg.norm(self.offsets, axis=1)

    def bone_length_dict(self) -> dict[str, float]:
        return {b: float(length) for b, length in zip(BONE_NAMES, self.bone_lengths[1:])}

    def rest_positions(self) -> np.ndarray:
        """(22, 3) joint positions of the rest pose with the pelvis at the origin."""
        pos = np.zeros((NUM_JOINTS, 3))
        for j in range(1, NUM_JOINTS):
            pos[j] = pos[PARENTS[j]] + self.offsets[j]
        return pos

    def standing_height(self) -> float:
        """Top of the head above the lowest joint in the rest pose (metres)."""
        y = self.rest_positions()[:, 1]
        return float(y.max() - y.min())

    def leg_length(self) -> float:
        """Hip-to-ankle chain length, averaged over both legs: scales the root trajectory when re-posing."""
        lengths = self.bone_lengths
        return float((lengths[4] + lengths[7] + lengths[5] + lengths[8]) / 2)

    @staticmethod
    def from_lengths(lengths: np.ndarray, name: str = "custom") -> Skeleton:
        """Skeleton in the default T-pose from (22,) bone lengths (entry 0 ignored)."""
        offsets = REST_DIRECTIONS * np.asarray(lengths, dtype=np.float64)[:, None]
        offsets[0] = 0.0
        return Skeleton(offsets=offsets, name=name)


# A JSON number: strict, so "0.4" or true is an error naming the field instead of being coerced.
Number = Annotated[float, Field(strict=True)]


RIG_ID_PATTERN = r"^rig_[0-9a-f]{32}$"  # model/rig/report.py's rig_id: the file's content address


class SkeletonSpec(BaseModel):
    """Skeleton JSON as users send it. Validated into a `Skeleton` by `resolve_skeleton`."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"preset": "default", "scale": 1.0},
                {"units": "cm", "preset": "tall_adult", "bone_lengths": {"left_knee": 48.0, "right_knee": 48.0}},
                {"preset": "default", "offsets": {"left_foot": [0.02, -0.05, 0.11]}},
            ]
        },
    )

    units: Literal["m", "cm"] = Field("m", description="Units of bone_lengths and offsets.")
    preset: str | None = Field(
        None, description="Named base skeleton (GET /v1/skeletons/presets). Given bones override it."
    )
    scale: Number = Field(1.0, description="Uniform scale applied to the preset (> 0); needs a preset.")
    bone_lengths: dict[str, Number] = Field(
        default_factory=dict,
        description="Bone name (its child joint, e.g. 'left_knee') → length. Without a preset all 21 bones.",
    )
    offsets: dict[str, tuple[Number, Number, Number]] = Field(
        default_factory=dict,
        description="Optional rest-pose vectors parent → child; they fix length and rest direction.",
    )
    rig_id: str | None = Field(
        None,
        pattern=RIG_ID_PATTERN,
        description="A rig registered with POST /v1/rigs (given alone): generate on its measured skeleton and "
        "write the file on its own joints.",
    )


class SkeletonError(InvalidInputError):
    """Invalid skeleton JSON; `details` names every problem."""

    summary = "invalid skeleton"


@lru_cache(maxsize=1)
def presets() -> dict[str, Skeleton]:
    """Named skeletons from presets.json (bone lengths in metres, default T-pose rest)."""
    raw = json.loads(PRESETS_FILE.read_text())
    return {
        name: Skeleton.from_lengths(np.array([0.0] + [entry["bone_lengths"][b] for b in BONE_NAMES]), name)
        for name, entry in raw["presets"].items()
    }


def preset_descriptions() -> dict[str, str]:
    return {name: entry["description"] for name, entry in json.loads(PRESETS_FILE.read_text())["presets"].items()}


def skeleton_json_schema() -> dict[str, Any]:
    """JSON Schema of the skeleton JSON: SkeletonSpec's, with the bone and preset names spelled out."""
    schema = SkeletonSpec.model_json_schema()
    schema["description"] = (
        f"Bone lengths of a {NUM_JOINTS}-joint skeleton (HumanML3D topology). A bone is named by its child "
        f"joint; parent → child: {', '.join(f'{JOINT_NAMES[PARENTS[j]]}→{JOINT_NAMES[j]}' for j in range(1, NUM_JOINTS))}. "
        f"Presets: {', '.join(presets())}. Limits: each bone > 0 and <= {MAX_BONE_M} m; standing height "
        f"{HEIGHT_RANGE_M[0]}–{HEIGHT_RANGE_M[1]} m; offsets may differ from a given bone length by at most "
        f"{OFFSET_LENGTH_TOLERANCE:.0%}."
    )
    props = schema["properties"]
    for field in ("bone_lengths", "offsets"):
        props[field]["propertyNames"] = {"enum": list(BONE_NAMES)}
    props["bone_lengths"]["additionalProperties"]["exclusiveMinimum"] = 0
    props["scale"]["exclusiveMinimum"] = 0
    props["preset"]["anyOf"][0]["enum"] = list(presets())
    return schema


def _finite(value: Any) -> float | None:
    """value as a finite float; None for non-numbers (bools included), NaN, ±inf and ints beyond float."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def resolve_skeleton(data: SkeletonSpec | dict[str, Any] | None) -> Skeleton:
    """Validate skeleton JSON and resolve it to metres. Raises SkeletonError naming each offending field."""
    if data is None:
        data = {"preset": "default"}
    if isinstance(data, SkeletonSpec):
        data = data.model_dump(exclude_unset=True)
    if not isinstance(data, dict):
        raise SkeletonError([{"loc": ["skeleton"], "msg": "must be a JSON object"}])
    errors: list[dict[str, Any]] = []

    def error(loc: list[Any], msg: str) -> None:
        errors.append({"loc": ["skeleton", *loc], "msg": msg})

    if data.get("rig_id") is not None:  # a rig lives in the service that registered it, not in the JSON
        raise SkeletonError([{"loc": ["skeleton", "rig_id"], "msg": "a rig id is resolved by the service that "
                              "registered the rig (POST /v1/rigs); elsewhere give the rig file"}])  # fmt: skip
    for key in data:
        if key not in SkeletonSpec.model_fields:
            error([key], f"unknown field; allowed: {', '.join(SkeletonSpec.model_fields)}")
    units = data.get("units", "m")
    if units not in ("m", "cm"):
        error(["units"], "must be 'm' or 'cm'")
        units = "m"
    unit = 0.01 if units == "cm" else 1.0

    scale = _finite(data.get("scale", 1.0))
    if scale is None or scale <= 0:
        error(["scale"], "must be a finite number > 0")
        scale = 1.0
    elif scale != 1.0 and data.get("preset") is None:
        error(["scale"], "scales a preset; without a preset give the bone lengths directly")

    preset_name = data.get("preset")
    base: Skeleton | None = None
    if preset_name is not None:
        if not isinstance(preset_name, str) or preset_name not in presets():
            error(["preset"], f"unknown preset {preset_name!r}; available: {', '.join(presets())}")
        else:
            base = presets()[preset_name]
    offsets = base.offsets * scale if base is not None else np.zeros((NUM_JOINTS, 3))
    given = np.zeros(NUM_JOINTS, dtype=bool)

    lengths = data.get("bone_lengths")
    if lengths is None:
        lengths = {}
    elif not isinstance(lengths, dict):
        error(["bone_lengths"], "must be an object mapping bone name to length")
        lengths = {}
    metres: dict[str, float] = {}  # the valid given lengths
    for bone, value in lengths.items():
        number = _finite(value)
        if bone not in JOINT_INDEX or bone == JOINT_NAMES[0]:
            error(["bone_lengths", bone], f"unknown bone; bones are: {', '.join(BONE_NAMES)}")
        elif number is None:
            error(["bone_lengths", bone], "must be a finite number")
        elif number * unit <= 0:
            error(["bone_lengths", bone], "must be > 0")
        elif number * unit > MAX_BONE_M:
            error(["bone_lengths", bone], f"{number * unit:.4g} m is longer than the {MAX_BONE_M} m limit")
        else:
            j = JOINT_INDEX[bone]
            metres[bone] = number * unit
            offsets[j] = REST_DIRECTIONS[j] * metres[bone]
            given[j] = True

    vectors = data.get("offsets")
    if vectors is None:
        vectors = {}
    elif not isinstance(vectors, dict):
        error(["offsets"], "must be an object mapping bone name to [x, y, z]")
        vectors = {}
    for bone, vector in vectors.items():
        loc = ["offsets", bone]
        if bone not in JOINT_INDEX or bone == JOINT_NAMES[0]:
            error(loc, f"unknown bone; bones are: {', '.join(BONE_NAMES)}")
            continue
        if not isinstance(vector, (list, tuple)) or len(vector) != 3:
            error(loc, "must be a list of 3 numbers [x, y, z]")
            continue
        components = [_finite(v) for v in vector]
        if any(c is None for c in components):
            error(loc, "all 3 components must be finite numbers")
            continue
        vec = np.array(components, dtype=np.float64) * unit
        norm = math.hypot(*vec)  # no overflow for huge components
        if norm <= 0:
            error(loc, "has zero length")
            continue
        if norm > MAX_BONE_M:
            error(loc, f"{norm:.4g} m is longer than the {MAX_BONE_M} m limit")
            continue
        j = JOINT_INDEX[bone]
        if bone in metres:
            length = metres[bone]
            if abs(norm - length) > OFFSET_LENGTH_TOLERANCE * length:
                error(loc, f"length {norm:.4f} m disagrees with bone_lengths.{bone} = {length:.4f} m by more than 1%")
                continue
            vec *= length / norm  # the stated length wins; the offset gives the direction
        offsets[j] = vec
        given[j] = True

    if base is None and preset_name is None:
        missing = [b for b in BONE_NAMES if b not in lengths and b not in vectors]  # given but invalid: reported above
        if missing:
            error(
                ["bone_lengths"],
                f"without a preset all 21 bones are required (or set a preset, e.g. 'default'); missing: {', '.join(missing)}",
            )
    if errors:
        raise SkeletonError(errors)

    skeleton = Skeleton(offsets=offsets, name=preset_name or "custom")
    height = skeleton.standing_height()
    if not HEIGHT_RANGE_M[0] <= height <= HEIGHT_RANGE_M[1]:
        raise SkeletonError(
            [
                {
                    "loc": ["skeleton"],
                    "msg": f"standing height {height:.3f} m is outside {HEIGHT_RANGE_M[0]}–{HEIGHT_RANGE_M[1]} m",
                }
            ]
        )
    if scale != 1.0 or given.any():
        skeleton = Skeleton(offsets=offsets, name="custom")
    return skeleton


def spec_errors(error: ValidationError) -> list[dict[str, Any]]:
    """pydantic errors in the project's {"loc", "msg"} shape (used by the HTTP and gRPC adapters)."""
    return [{"loc": [str(p) for p in e["loc"]], "msg": e["msg"]} for e in error.errors()]
