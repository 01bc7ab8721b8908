"""Acclaim ASF/AMC (CMU, HDM05): one `.asf` skeleton per actor, `.amc` motions beside it.

Forward kinematics as Acclaim defines it: per bone, C is the rotation of its `axis` angles and M that of the
frame's dof values (x, then y, then z: Rz·Ry·Rx for column vectors); its world rotation is R_parent·C·M·C⁻¹
and its end is start + length·R·direction. A joint is where its bone starts (the CMU name preset's reading).
Lengths are in the ASF's `length` unit: stored value / unit = inches. HDM05 keeps its own train/ and test/
folders (by actor); the label is the class folder's motion name (HDM_<actor>_<motion>_<take>_<fps>.amc).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ...rig import canonical_positions
from ..sanity import clip_problem, rig_bones
from .clip import FPS, Clip, SourceError, at_fps, mapping_of

INCH_M = 0.0254
_AMC_NAME = re.compile(r"HDM_(?P<actor>[a-z]+)_(?P<motion>.+)_\d+_(?P<fps>\d+)$", re.IGNORECASE)


def _euler(angles_rad: np.ndarray, axes: str) -> np.ndarray:
    """(..., n) angles about `axes` (e.g. "xyz"), the first applied first → (..., 3, 3)."""
    out = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3)).copy()
    for k, axis in enumerate(axes.lower()):
        c, s = np.cos(angles_rad[..., k]), np.sin(angles_rad[..., k])
        i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
        r = np.broadcast_to(np.eye(3), out.shape).copy()
        r[..., i, i], r[..., i, j], r[..., j, i], r[..., j, j] = c, -s, s, c
        out = r @ out
    return out


@dataclass(frozen=True)
class AsfSkeleton:
    names: tuple[str, ...]  # "root" first, then bones parents before children
    parents: tuple[int, ...]
    directions: np.ndarray  # (J, 3) unit vectors, world rest frame; root: 0
    lengths: np.ndarray  # (J,) metres; root: 0
    axes: np.ndarray  # (J, 3, 3) C
    dofs: tuple[tuple[str, ...], ...]  # per joint its channels in file order ("tx", …, "rz")
    degrees: bool

    def world_positions(self, values: dict[str, np.ndarray], metres: float) -> np.ndarray:
        """Per bone (T, dofs) frame values → (T, J, 3) joint positions (each bone's start), metres."""
        T = len(values["root"])
        rot = np.empty((T, len(self.names), 3, 3))
        start = np.empty((T, len(self.names), 3))
        end = np.empty_like(start)
        scale = np.pi / 180 if self.degrees else 1.0
        for j, (name, parent, dofs) in enumerate(zip(self.names, self.parents, self.dofs, strict=True)):
            v = values.get(name, np.zeros((T, len(dofs))))
            turn = [k for k, d in enumerate(dofs) if d[0] == "r"]
            motion = _euler(v[:, turn] * scale, "".join(dofs[k][1] for k in turn))
            local = self.axes[j] @ motion @ self.axes[j].T
            if parent < 0:
                move = [k for k, d in enumerate(dofs) if d[0] == "t"]
                start[:, j] = 0.0
                start[:, j, ["xyz".index(dofs[k][1]) for k in move]] = v[:, move] * metres
                rot[:, j] = local
            else:
                start[:, j] = end[:, parent]
                rot[:, j] = rot[:, parent] @ local
            end[:, j] = start[:, j] + self.lengths[j] * np.einsum("tij,j->ti", rot[:, j], self.directions[j])
        return start


def _sections(lines: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    key = ""
    for line in lines:
        if line.startswith(":"):
            key, *rest = line[1:].split(None, 1)
            out[key] = rest
        elif key:
            out[key].append(line)
    return out


@cache
def read_asf(path: Path) -> tuple[AsfSkeleton, float]:
    """The skeleton and the metres per ASF length unit."""
    lines = [s.strip() for s in path.read_bytes().decode("latin-1").splitlines()]
    try:
        sec = _sections([s for s in lines if s and not s.startswith("#")])
        units = dict(s.split()[:2] for s in sec.get("units", []))
        metres = INCH_M / float(units.get("length", 1.0))
        degrees = units.get("angle", "deg").lower().startswith("deg")
        root = dict((s.split()[0], s.split()[1:]) for s in sec["root"])
        bones: dict[str, dict] = {
            "root": {
                "direction": np.zeros(3),
                "length": 0.0,
                "axis": _euler(np.radians(np.array(root["orientation"], float)), root["axis"][0]),
                "dof": tuple(c.lower() for c in root["order"]),
            }
        }
        bone: dict = {}
        for line in sec["bonedata"]:
            word, *args = line.split()
            if word == "begin":
                bone = {"dof": ()}
            elif word == "end":
                bones[bone["name"]] = bone
            elif word == "name":
                bone["name"] = args[0]
            elif word == "direction":
                bone["direction"] = np.array(args, float)
            elif word == "length":
                bone["length"] = float(args[0]) * metres
            elif word == "axis":
                angles = np.array(args[:3], float)
                bone["axis"] = _euler(np.radians(angles) if degrees else angles, args[3])
            elif word == "dof":
                bone["dof"] = tuple(a.lower() for a in args)
        children: dict[str, list[str]] = {}
        for line in sec["hierarchy"]:
            if line not in ("begin", "end"):
                parent, *kids = line.split()
                children.setdefault(parent, []).extend(kids)
    except (KeyError, ValueError, IndexError) as e:
        raise SourceError(path, f"not a readable ASF skeleton ({type(e).__name__}: {e})") from None
    names, parents = ["root"], [-1]
    for j, name in enumerate(names):  # breadth first: parents before children
        for child in children.get(name, []):
            if child not in bones:
                raise SourceError(path, f"hierarchy names bone {child!r} that :bonedata lacks")
            names.append(child)
            parents.append(j)
    skeleton = AsfSkeleton(
        names=tuple(names),
        parents=tuple(parents),
        directions=np.array([bones[n]["direction"] for n in names]),
        lengths=np.array([bones[n]["length"] for n in names]),
        axes=np.array([bones[n]["axis"] for n in names]),
        dofs=tuple(bones[n]["dof"] for n in names),
        degrees=degrees,
    )
    return skeleton, metres


def read_amc(path: Path, skeleton: AsfSkeleton) -> dict[str, np.ndarray]:
    """Per bone its (T, dofs) values; frames are the lines after each frame-number line."""
    frames: list[dict[str, list[float]]] = []
    for number, raw in enumerate(path.read_bytes().decode("latin-1").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ":")):
            continue
        if line.isdigit():
            frames.append({})
            continue
        name, *values = line.split()
        dofs = skeleton.dofs[skeleton.names.index(name)] if name in skeleton.names else None
        if not frames or dofs is None or len(values) != len(dofs):
            raise SourceError(path, f"line {number}: {line[:60]!r} does not fit the ASF skeleton")
        frames[-1][name] = [float(x) for x in values]
    if not frames:
        raise SourceError(path, "no frames")
    try:
        return {n: np.array([f[n] for f in frames]) for n in frames[0]}
    except KeyError as e:
        raise SourceError(path, f"a frame lacks bone {e.args[0]}") from None


def read_asf_amc(root: Path) -> Iterator[Clip]:
    """Every .amc/.AMC below `root`, with the HDM_<actor>.asf (else the only .asf) of its folder."""
    for amc in sorted(p for p in root.rglob("*") if p.suffix.lower() == ".amc"):
        match = _AMC_NAME.match(amc.stem)
        asf_files = sorted(amc.parent.glob("*.asf"))
        asf = amc.parent / f"HDM_{match['actor']}.asf" if match else (asf_files[0] if len(asf_files) == 1 else None)
        if asf is None or not asf.exists():
            raise SourceError(amc, "no ASF skeleton for it in its folder")
        skeleton, metres = read_asf(asf)
        world = skeleton.world_positions(read_amc(amc, skeleton), metres)
        fps = float(match["fps"]) if match else 120.0
        names, parents = list(skeleton.names), list(skeleton.parents)
        joints = mapping_of(names, parents, _rest(skeleton))
        positions = canonical_positions(joints, names, world)
        relative = amc.relative_to(root)
        split = next((s for s in ("train", "val", "test") if s in relative.parts[:-1]), None)
        yield Clip(
            name=relative.as_posix(),
            positions=at_fps(positions, np.arange(len(positions)) / fps) if fps != FPS else positions,
            problem=clip_problem(positions, fps, (world, rig_bones(joints, names, parents))),
            label=match["motion"] if match else amc.parent.name,
            split=split,
        )


def _rest(skeleton: AsfSkeleton) -> np.ndarray:
    """(J, 3) rest joint positions: every bone along its direction, from the root at the origin."""
    ends = np.zeros((len(skeleton.names), 3))
    starts = np.zeros_like(ends)
    for j, parent in enumerate(skeleton.parents):
        starts[j] = ends[parent] if parent >= 0 else 0.0
        ends[j] = starts[j] + skeleton.lengths[j] * skeleton.directions[j]
    return starts
