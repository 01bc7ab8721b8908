"""glTF 2.0 rig reader (.gltf / .glb, VRM 0.x and 1.0 included), with pygltflib.

The joints are the largest skin's (without a skin: every node that holds no mesh or camera); their rest pose
is the nodes' TRS. The GLB container is checked here before pygltflib sees it, so a truncated file names the
chunk that is short. The node graph is checked for what glTF forbids and a parser could loop on: a node with
two parents, a cycle, a child index out of range. VRM humanBones are read from the file's extension.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pygltflib as g

from .rig import MAX_JOINTS, Rig, check_finite, check_joints, fail, matrix_to_trs, quat_to_matrix

MAX_NODES = 64 * MAX_JOINTS  # joints plus meshes, lights, props: a character file has far fewer
GLB_MAGIC, GLB_JSON, GLB_BIN = b"glTF", 0x4E4F534A, 0x004E4942


def glb_json(data: bytes) -> str:
    """The JSON chunk of a GLB container, after checking the header and every chunk's length."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise fail(["glb", "header"], "not a GLB file (no 'glTF' magic or shorter than its 12-byte header)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise fail(["glb", "header", "version"], f"GLB version {version}; only glTF 2.0 is supported")
    if length != len(data):
        raise fail(["glb", "header", "length"], f"header says {length} bytes, the file has {len(data)} (truncated?)")
    chunk_length, chunk_type = struct.unpack_from("<II", data, 12)
    if chunk_type != GLB_JSON:
        raise fail(["glb", "chunks", 0], "the first chunk is not JSON")
    if 20 + chunk_length > len(data):
        raise fail(["glb", "chunks", 0], f"JSON chunk of {chunk_length} bytes runs past the end of the file")
    return data[20 : 20 + chunk_length].decode("utf-8", errors="replace")


def _parse(text: str) -> g.GLTF2:
    try:
        raw = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise fail(["gltf", "json"], f"not valid JSON: {exc}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("nodes", []), list):
        raise fail(["gltf", "json"], "not a glTF document (an object with a 'nodes' list)")
    if len(raw.get("nodes", [])) > MAX_NODES:
        raise fail(["gltf", "nodes"], f"has {len(raw['nodes'])} nodes; at most {MAX_NODES} are accepted")
    try:
        return g.GLTF2.from_dict(raw)
    except Exception as exc:  # pygltflib's dataclass loader raises whatever the bad field provokes
        raise fail(["gltf", "json"], f"not a glTF 2.0 document: {exc}") from None


def _node_parents(nodes: list[g.Node]) -> list[int]:
    """Parent node of each node (−1 for scene roots); refuses out-of-range children, two parents and cycles."""
    parent = [-1] * len(nodes)
    for i, node in enumerate(nodes):
        for c in node.children or []:
            if not isinstance(c, int) or not 0 <= c < len(nodes):
                raise fail(["gltf", "nodes", i, "children"], f"child {c!r} is not a node index")
            if parent[c] >= 0 or c == i:
                raise fail(["gltf", "nodes", c], f"node has two parents ({parent[c]} and {i}) or is its own child")
            parent[c] = i
    state = [0] * len(nodes)  # 0 unvisited, 1 on the current walk, 2 known to reach a root
    for start in range(len(nodes)):
        walk, n = [], start
        while n >= 0 and state[n] == 0:
            state[n] = 1
            walk.append(n)
            n = parent[n]
        if n >= 0 and state[n] == 1:
            raise fail(["gltf", "nodes", n], "the node graph has a cycle through this node")
        for w in walk:
            state[w] = 2
    return parent


def _trs(node: g.Node, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        if node.matrix is not None:
            return matrix_to_trs(np.array(node.matrix, dtype=np.float64).reshape(4, 4).T)  # stored column-major
        t = np.array(node.translation if node.translation is not None else [0.0, 0.0, 0.0], dtype=np.float64)
        x, y, z, w = node.rotation if node.rotation is not None else [0.0, 0.0, 0.0, 1.0]
        s = np.array(node.scale if node.scale is not None else [1.0, 1.0, 1.0], dtype=np.float64)
        r = np.array([w, x, y, z], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise fail(["gltf", "nodes", i], f"bad transform: {exc}") from None
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,):
        raise fail(["gltf", "nodes", i], "translation, rotation and scale need 3, 4 and 3 numbers")
    if not np.isfinite(r).all() or np.linalg.norm(r) < 1e-6:
        raise fail(["gltf", "nodes", i, "rotation"], "is not a finite non-zero quaternion")
    return t, r, s


def _local_matrix(node: g.Node, i: int) -> np.ndarray:
    t, r, s = _trs(node, i)
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(r) * s
    m[:3, 3] = t
    return m


def _vrm_bones(gltf: g.GLTF2) -> dict[str, int]:
    """VRM humanBones as bone name → node: VRM 0.x lists {"bone", "node"}, VRM 1.0 maps bone → {"node"}."""
    extensions: dict[str, Any] = gltf.extensions or {}
    if "VRMC_vrm" in extensions:
        bones = extensions["VRMC_vrm"].get("humanoid", {}).get("humanBones", {})
        return {name: b["node"] for name, b in bones.items() if isinstance(b, dict) and isinstance(b.get("node"), int)}
    if "VRM" in extensions:
        bones = extensions["VRM"].get("humanoid", {}).get("humanBones", [])
        return {b["bone"]: b["node"] for b in bones if isinstance(b, dict) and isinstance(b.get("node"), int)}
    return {}


def read_gltf_rig(data: bytes, fmt: str) -> Rig:
    """`fmt` is "glb" or "gltf" (JSON; a .vrm is a GLB)."""
    gltf = _parse(glb_json(data) if fmt == "glb" else data.decode("utf-8", errors="replace"))
    nodes = gltf.nodes
    node_parent = _node_parents(nodes)
    skins = [s for s in gltf.skins if s.joints]
    if skins:
        skin = max(range(len(skins)), key=lambda k: len(skins[k].joints))
        members = list(skins[skin].joints)
        if len(members) > MAX_JOINTS:
            raise fail(["gltf", "skins", skin, "joints"], f"has {len(members)} joints; at most {MAX_JOINTS}")
        if any(not isinstance(n, int) or not 0 <= n < len(nodes) for n in members):
            raise fail(["gltf", "skins", skin, "joints"], "a joint is not a node index")
    else:
        skin = None
        members = [i for i, n in enumerate(nodes) if n.mesh is None and n.camera is None]
    is_joint = set(members)

    def joint_parent(n: int) -> int:  # nearest ancestor that is a joint, else −1
        p = node_parent[n]
        while p >= 0 and p not in is_joint:
            p = node_parent[p]
        return p

    def depth(n: int) -> int:
        d, p = 0, node_parent[n]
        while p >= 0:
            d, p = d + 1, node_parent[p]
        return d

    order = sorted(set(members), key=depth)  # parents before children
    index = {n: j for j, n in enumerate(order)}
    names = [nodes[n].name or f"node{n}" for n in order]
    parents = [index.get(joint_parent(n), -1) for n in order]
    check_joints(names, parents, ["gltf", "joints"])
    trs = [_trs(nodes[n], n) for n in order]
    offsets, rotations, scales = (np.array([t[k] for t in trs]) for k in range(3))
    check_finite(np.concatenate((offsets, scales), axis=1), names, "rest translation or scale", ["gltf", "joints"])

    root_parent = np.eye(4)
    p = node_parent[order[0]]
    while p >= 0:
        root_parent = _local_matrix(nodes[p], p) @ root_parent
        p = node_parent[p]
    if not np.isfinite(root_parent).all():
        raise fail(["gltf", "nodes", node_parent[order[0]]], "the skeleton's parent transform is not finite")
    bones = _vrm_bones(gltf)
    humanoid = {bone: nodes[n].name or f"node{n}" for bone, n in bones.items() if n in index}
    warnings = [] if len(humanoid) == len(bones) else ["some VRM humanBones are not skin joints and were ignored"]
    has_mesh = any(n.mesh is not None and n.skin is not None for n in nodes)
    return Rig(format=fmt, names=tuple(names), parents=tuple(parents), offsets=offsets, rotations=rotations,
               scales=scales, metres_per_unit=1.0, up_axis="Y", root_parent=root_parent, nodes=tuple(order), skin=skin,
               humanoid=humanoid, has_mesh=has_mesh, warnings=tuple(warnings))  # fmt: skip
