"""USD rig reader (UsdSkel, usd-core): .usda, .usdc and .usdz; the Skeleton prim with the most joints.

The rest pose is the Skeleton's restTransforms (local), else its bindTransforms (world) made local. Units and
up axis are the stage's (unauthored metersPerUnit means centimetres, as USD says). A rig file must be
self-contained: sublayers, references and payloads to other files are refused, so reading a file never opens
another. A .usdz is checked before pxr unpacks it: USDZ stores its files uncompressed, so any compressed entry
(a zip bomb's only way to grow) or entries adding up to more than the archive are refused.
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from .rig import MAX_JOINTS, RigFileError, UserRig, check_finite, check_joints, fail, matrix_to_trs

MAX_USDZ_ENTRIES = 1000


def check_usdz(data: bytes) -> None:
    try:
        entries = zipfile.ZipFile(io.BytesIO(data)).infolist()
    except (zipfile.BadZipFile, ValueError, OSError) as exc:
        raise fail(["usdz"], f"not a zip archive: {exc}") from None
    if not entries or len(entries) > MAX_USDZ_ENTRIES:
        raise fail(["usdz"], f"holds {len(entries)} files; 1–{MAX_USDZ_ENTRIES} expected")
    for entry in entries:
        if entry.compress_type != zipfile.ZIP_STORED:
            raise fail(["usdz", entry.filename], "is compressed; USDZ stores its files uncompressed")
    if sum(e.file_size for e in entries) > len(data):
        raise fail(["usdz"], "its files add up to more than the archive (a zip bomb?)")
    if not entries[0].filename.lower().endswith((".usda", ".usdc", ".usd")):
        raise fail(["usdz", entries[0].filename], "the first file of a USDZ must be its USD layer")


def _open(path: Path) -> Usd.Stage:
    layer = Sdf.Layer.FindOrOpen(str(path))
    if layer is None:
        raise fail(["usd"], "cannot parse the layer")
    external = sorted(layer.GetCompositionAssetDependencies())
    if external:
        raise fail(["usd", "layer"], f"refers to other files ({', '.join(external[:3])}); send one self-contained file")
    return Usd.Stage.Open(layer)


def read_usd_rig(data: bytes, fmt: str) -> UserRig:
    """`fmt` is "usda", "usdc" or "usdz"."""
    if fmt == "usdz":
        check_usdz(data)
    with tempfile.TemporaryDirectory(prefix="omniskel-rig-") as tmp:
        path = Path(tmp) / f"rig.{fmt}"  # pxr picks the file format by extension
        path.write_bytes(data)
        try:
            return _read(_open(path), fmt)
        except RigFileError:
            raise
        except Exception as exc:  # pxr: Tf.ErrorException from its parsers, UnicodeDecodeError from bad names, …
            raise fail(["usd"], f"cannot parse: {_message(exc)}") from None


def _message(exc: Exception) -> str:
    """An exception's text, shortened; pxr's own may not even decode (invalid UTF-8 in the file's names)."""
    try:
        text = " ".join(str(exc).split())
    except UnicodeDecodeError:
        text = "the file holds text that is not UTF-8"
    return f"{type(exc).__name__}: {text[:300]}"


def _read(stage: Usd.Stage, fmt: str) -> UserRig:
    """The rig of an opened stage (inside read_usd_rig's error boundary)."""
    skeletons = [UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    if not skeletons:
        raise fail(["usd"], "has no UsdSkel Skeleton prim")
    skeleton = max(skeletons, key=lambda s: len(s.GetJointsAttr().Get() or []))
    where = ["usd", str(skeleton.GetPath())]
    joints = list(skeleton.GetJointsAttr().Get() or [])
    if len(joints) > MAX_JOINTS:
        raise fail([*where, "joints"], f"has {len(joints)} joints; at most {MAX_JOINTS} are accepted")
    topology = UsdSkel.Topology(joints)
    valid, reason = topology.Validate()
    if not valid:
        raise fail([*where, "joints"], reason)
    parents = [int(p) for p in topology.GetParentIndices()]
    names = list(skeleton.GetJointNamesAttr().Get() or []) or [str(j).split("/")[-1] for j in joints]
    if len(names) != len(joints):
        raise fail([*where, "jointNames"], f"{len(names)} names for {len(joints)} joints")
    check_joints([str(n) for n in names], parents, [*where, "joints"])
    rest = skeleton.GetRestTransformsAttr().Get()
    if rest is not None and len(rest) == len(joints):
        local = np.array(rest, dtype=np.float64).transpose(0, 2, 1)  # Gf row vectors → column vectors
    else:
        bind = skeleton.GetBindTransformsAttr().Get()
        if bind is None or len(bind) != len(joints):
            raise fail(where, "has neither restTransforms nor bindTransforms for every joint")
        world = np.array(bind, dtype=np.float64).transpose(0, 2, 1)
        local = np.array([world[j] if p < 0 else np.linalg.inv(world[p]) @ world[j] for j, p in enumerate(parents)])
    check_finite(local, names, "rest transform", where)
    trs = [matrix_to_trs(m) for m in local]
    offsets, rotations, scales = (np.array([t[k] for t in trs]) for k in range(3))
    root_parent = np.array(skeleton.ComputeLocalToWorldTransform(Usd.TimeCode.Default())).T
    metres = float(UsdGeom.GetStageMetersPerUnit(stage))
    up = str(UsdGeom.GetStageUpAxis(stage))
    has_mesh = any(p.IsA(UsdGeom.Mesh) and p.HasAPI(UsdSkel.BindingAPI) for p in stage.Traverse())
    warnings = (
        [] if UsdGeom.StageHasAuthoredMetersPerUnit(stage) else ["metersPerUnit unauthored: centimetres, as USD says"]
    )
    if up not in ("Y", "Z"):
        raise fail(["usd", "upAxis"], f"{up!r}; Y or Z expected")
    return UserRig(format=fmt, names=tuple(str(n) for n in names), parents=tuple(parents), offsets=offsets,
               rotations=rotations, scales=scales, metres_per_unit=metres, up_axis=up, root_parent=root_parent,
               skeleton_path=str(skeleton.GetPath()), has_mesh=has_mesh, warnings=tuple(warnings))  # fmt: skip
