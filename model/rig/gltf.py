"""glTF 2.0 rig reader (.gltf / .glb, VRM 0.x and 1.0 included).

The joints are the largest skin's (without a skin: every node that holds no mesh or camera); their rest pose
is the nodes' TRS. The GLB container is checked here, so a truncated file names the chunk that is short. The
node graph is checked for what glTF forbids and a walker could loop on: a node with two parents, a cycle, a
child index out of range. VRM humanBones are read from the file's extension (VRM 0.x "VRM", 1.0 "VRMC_vrm").

The reader takes the few fields it needs from the JSON itself, not through pygltflib's document model:
pygltflib decodes every object through dataclasses_json (measured: 90 ms for the 22-joint file the exporter
writes), which alone would spend the 200 ms a 100-joint rig with a mesh may take to register. A writer that
rewrites the user's whole file can still load it with pygltflib.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

from .rig import MAX_JOINTS, UserRig, check_finite, check_joints, fail, matrix_to_trs, quat_to_matrix

MAX_NODES = 64 * MAX_JOINTS  # joints plus meshes, lights, props: a character file has far fewer
GLB_MAGIC, GLB_JSON_CHUNK = b"glTF", 0x4E4F534A


def glb_json(data: bytes) -> str:
    """The JSON chunk of a GLB container, after checking the header and the chunk's length."""
    if len(data) < 20 or data[:4] != GLB_MAGIC:
        raise fail(["glb", "header"], "not a GLB file (no 'glTF' magic, or shorter than its headers)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise fail(["glb", "header", "version"], f"GLB version {version}; only glTF 2.0 is supported")
    if length != len(data):
        raise fail(["glb", "header", "length"], f"header says {length} bytes, the file has {len(data)} (truncated?)")
    chunk_length, chunk_type = struct.unpack_from("<II", data, 12)
    if chunk_type != GLB_JSON_CHUNK:
        raise fail(["glb", "chunks", 0], "the first chunk is not JSON")
    if 20 + chunk_length > len(data):
        raise fail(["glb", "chunks", 0], f"JSON chunk of {chunk_length} bytes runs past the end of the file")
    return data[20 : 20 + chunk_length].decode("utf-8", errors="replace")


def _document(text: str) -> dict[str, Any]:
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise fail(["gltf", "json"], f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("nodes"), list) or not doc["nodes"]:
        raise fail(["gltf", "nodes"], "a glTF rig needs a non-empty 'nodes' list")
    if len(doc["nodes"]) > MAX_NODES:
        raise fail(["gltf", "nodes"], f"has {len(doc['nodes'])} nodes; at most {MAX_NODES} are accepted")
    for i, node in enumerate(doc["nodes"]):
        if not isinstance(node, dict):
            raise fail(["gltf", "nodes", i], "is not an object")
    return doc


def _node_parents(nodes: list[dict[str, Any]]) -> list[int]:
    """Parent node of each node (−1 for scene roots); refuses bad children, two parents and cycles."""
    parent = [-1] * len(nodes)
    for i, node in enumerate(nodes):
        children = node.get("children", [])
        if not isinstance(children, list):
            raise fail(["gltf", "nodes", i, "children"], "is not a list")
        for c in children:
            if not isinstance(c, int) or isinstance(c, bool) or not 0 <= c < len(nodes):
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


def _numbers(node: dict[str, Any], key: str, default: list[float], i: int) -> np.ndarray:
    value = node.get(key, default)
    if (
        not isinstance(value, list)
        or len(value) != len(default)
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise fail(["gltf", "nodes", i, key], f"must be {len(default)} numbers")
    return np.array(value, dtype=np.float64)


def _trs(node: dict[str, Any], i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A node's rest translation (3,), rotation (w, x, y, z) and scale (3,)."""
    if "matrix" in node:
        matrix = _numbers(node, "matrix", [0.0] * 16, i).reshape(4, 4).T  # stored column-major
        if not np.isfinite(matrix).all():
            raise fail(["gltf", "nodes", i, "matrix"], "is not finite")
        return matrix_to_trs(matrix)
    x, y, z, w = _numbers(node, "rotation", [0.0, 0.0, 0.0, 1.0], i)
    rotation = np.array([w, x, y, z])
    if not np.isfinite(rotation).all() or np.linalg.norm(rotation) < 1e-6:
        raise fail(["gltf", "nodes", i, "rotation"], "is not a finite non-zero quaternion")
    return _numbers(node, "translation", [0.0] * 3, i), rotation, _numbers(node, "scale", [1.0] * 3, i)


def _local_matrix(node: dict[str, Any], i: int) -> np.ndarray:
    t, r, s = _trs(node, i)
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(r) * s
    m[:3, 3] = t
    return m


def _vrm_bones(doc: dict[str, Any]) -> dict[str, int]:
    """VRM humanBones as bone name → node: VRM 0.x lists {"bone", "node"}, VRM 1.0 maps bone → {"node"}."""
    extensions = doc.get("extensions") if isinstance(doc.get("extensions"), dict) else {}
    vrm1 = extensions.get("VRMC_vrm", {}) if isinstance(extensions.get("VRMC_vrm"), dict) else {}
    vrm0 = extensions.get("VRM", {}) if isinstance(extensions.get("VRM"), dict) else {}
    if vrm1:
        bones = (vrm1.get("humanoid") or {}).get("humanBones") or {}
        pairs = (
            [(name, b.get("node")) for name, b in bones.items() if isinstance(b, dict)]
            if isinstance(bones, dict)
            else []
        )
    else:
        bones = (vrm0.get("humanoid") or {}).get("humanBones") or []
        pairs = (
            [(b.get("bone"), b.get("node")) for b in bones if isinstance(b, dict)] if isinstance(bones, list) else []
        )
    return {name: n for name, n in pairs if isinstance(name, str) and isinstance(n, int)}


def read_gltf_rig(data: bytes, fmt: str) -> UserRig:
    """`fmt` is "glb" or "gltf" (JSON; a .vrm is a GLB)."""
    doc = _document(glb_json(data) if fmt == "glb" else data.decode("utf-8", errors="replace"))
    nodes = doc["nodes"]
    node_parent = _node_parents(nodes)
    skins = doc.get("skins") if isinstance(doc.get("skins"), list) else []
    skin_joints = [s.get("joints") if isinstance(s, dict) and isinstance(s.get("joints"), list) else [] for s in skins]
    if any(skin_joints):
        skin = max(range(len(skin_joints)), key=lambda k: len(skin_joints[k]))
        members = skin_joints[skin]
        if any(not isinstance(n, int) or isinstance(n, bool) or not 0 <= n < len(nodes) for n in members):
            raise fail(["gltf", "skins", skin, "joints"], "a joint is not a node index")
    else:
        skin = None
        members = [i for i, n in enumerate(nodes) if "mesh" not in n and "camera" not in n]
    if len(members) > MAX_JOINTS:
        where = ["gltf", "skins", skin, "joints"] if skin is not None else ["gltf", "nodes"]
        raise fail(where, f"has {len(members)} joints; at most {MAX_JOINTS} are accepted")
    is_joint = set(members)

    def joint_parent(n: int) -> int:  # nearest ancestor that is a joint, else −1
        p = node_parent[n]
        while p >= 0 and p not in is_joint:
            p = node_parent[p]
        return p

    depth = [-1] * len(nodes)
    for n in range(len(nodes)):  # each node's depth is computed once: O(nodes)
        walk = []
        while n >= 0 and depth[n] < 0:
            walk.append(n)
            n = node_parent[n]
        d = depth[n] if n >= 0 else -1
        for w in reversed(walk):
            d += 1
            depth[w] = d
    order = sorted(is_joint, key=lambda n: (depth[n], n))  # parents before children
    index = {n: j for j, n in enumerate(order)}
    names = [nodes[n]["name"] if isinstance(nodes[n].get("name"), str) else f"node{n}" for n in order]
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
    bones = _vrm_bones(doc)
    humanoid = {bone: names[index[n]] for bone, n in bones.items() if n in index}
    warnings = [] if len(humanoid) == len(bones) else ["some VRM humanBones are not skin joints and were ignored"]
    has_mesh = any("mesh" in n and "skin" in n for n in nodes)
    return UserRig(format=fmt, names=tuple(names), parents=tuple(parents), offsets=offsets, rotations=rotations,
               scales=scales, metres_per_unit=1.0, up_axis="Y", root_parent=root_parent, nodes=tuple(order),
               skin=skin, humanoid=humanoid, has_mesh=has_mesh, warnings=tuple(warnings))  # fmt: skip
