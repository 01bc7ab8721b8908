"""A rig → the 22 canonical joints: the one module that decides which of a rig's joints is which.

Used for users' rig files and (issue 23) for mocap corpora alike. The input is the rig's joint names, parents
and rest positions (metres, Y up); the output is a `RigMapping`, whose entries have the shape of the dataset's
joint maps: a joint name, or {"between": [a, b], "t": t} for a canonical joint the rig has no counterpart for
(folded into the bone between two of its joints).

How, in order:
1. Names: every name is normalised (namespace and tool prefixes dropped, camelCase and separators split, the
   side markers L/Left/_l/.L taken out, digits unpadded) and looked up in the name presets (names/*.json); the
   family matching most joints decides. VRM files bring their humanBones, which are looked up instead.
2. Tree shape, for the limb joints names did not decide: the pelvis is the joint whose subtrees go down twice
   (legs) and up once (spine); the arms branch off the upper spine sideways; left is the side the character's
   left points to (+X, or from the toes' direction when the rig has feet).
3. Chains: the spine is the path pelvis → the joint the arms and the neck branch from (spine3), the neck the
   path from there to the head. Longer chains map their first, middle and last joints; shorter ones fold, and
   so does a missing collar (an upper arm hanging off the spine: the collar sits halfway along that bone).
A user's `joint_map` ({canonical: joint}) overrides any of this. Whatever cannot be found raises
UnmappableRigError listing every missing chain or joint.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ..skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from .rig import UnmappableRigError

NAMES_DIR = Path(__file__).with_name("names")
GENERIC_FAMILY = "generic"  # the fallback spelling list: loses ties against any named family
NAME_PREFIXES = (("mixamorig",), ("cc", "base"), ("def",), ("bip", "1"))  # as normalised tokens (Bip01 → bip 1)
SIDES = {"l": "left", "left": "left", "r": "right", "right": "right"}
LIMBS = tuple(f"{side}_{j}" for j in ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist")
              for side in ("left", "right"))  # fmt: skip
NAMED = ("pelvis", "head", *LIMBS)  # joints names (or the tree's shape) decide; the spine and neck are chains
MIN_BONE_M = 1e-4  # a joint this close to its parent adds no bone (e.g. CMU's lhipjoint at the root)

Entry = str | dict[str, Any]  # a joint name, or {"between": [a, b], "t": t}

# What happens to a rig joint outside the mapping, by kind (the report says it per joint).
EXTRA_HANDLING = {
    "chain": "on a mapped spine or neck chain: takes its share of the canonical rotation along the chain",
    "twist": "twist joint: follows its parent's twist",
    "above_root": "above the pelvis: held at its rest transform (the pelvis carries the root motion)",
    "held": "held at its rest local rotation (fingers, toes, end, face and accessory joints)",
}


def name_key(name: str) -> str:
    """ "mixamorig:LeftUpLeg", "thigh_l", "DEF-upper_arm.L", "CC_Base_L_Thigh" → "left:upleg", "left:thigh", …"""
    base = re.split(r"[:|/]", name)[-1]
    tokens = [t.lower() for t in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", base)]
    tokens = [str(int(t)) if t.isdigit() else t for t in tokens]
    for prefix in NAME_PREFIXES:
        if tuple(tokens[: len(prefix)]) == prefix and len(tokens) > len(prefix):
            tokens = tokens[len(prefix) :]
            break
    sides = {SIDES[t] for t in tokens if t in SIDES}
    side = sides.pop() if len(sides) == 1 else ""
    return f"{side}:{''.join(t for t in tokens if t not in SIDES)}"


@dataclass(frozen=True)
class NameFamily:
    family: str
    description: str
    roles: dict[str, str]  # name_key → canonical joint, or "spine" / "neck" for chain members


@cache
def name_families() -> tuple[NameFamily, ...]:
    """The name presets, the generic list last."""
    families = []
    for path in sorted(NAMES_DIR.glob("*.json")):
        raw = json.loads(path.read_text())
        roles = {name_key(name): role for name, role in raw["joints"].items()}
        families.append(NameFamily(raw["family"], raw["description"], roles))
    return tuple(sorted(families, key=lambda f: f.family == GENERIC_FAMILY))


@dataclass(frozen=True)
class RigMapping:
    joints: dict[str, Entry]  # canonical joint → entry, all 22
    family: str  # the name preset used, "vrm" (humanBones) or "tree shape"
    decided_by: dict[str, str]  # canonical joint → "name", "tree", "chain", "fold" or "joint_map"
    extra_joints: dict[str, str]  # rig joint outside the mapping → a key of EXTRA_HANDLING
    warnings: tuple[str, ...]


def canonical_positions(joints: dict[str, Entry], names: list[str] | tuple[str, ...], world: np.ndarray) -> np.ndarray:
    """(..., J, 3) rig joint positions → (..., 22, 3) canonical joint positions."""
    index = {n: i for i, n in enumerate(names)}
    out = np.empty(world.shape[:-2] + (len(JOINT_NAMES), 3))
    for j, joint in enumerate(JOINT_NAMES):
        entry = joints[joint]
        if isinstance(entry, str):
            out[..., j, :] = world[..., index[entry], :]
        else:
            a, b = (world[..., index[n], :] for n in entry["between"])
            out[..., j, :] = a + entry["t"] * (b - a)
    return out


class _Tree:
    """The rig's hierarchy with rest positions: the questions the mapping asks of it."""

    def __init__(self, names: tuple[str, ...], parents: tuple[int, ...], positions: np.ndarray):
        self.names, self.parents, self.pos = names, parents, positions
        self.children: list[list[int]] = [[] for _ in names]
        for j, p in enumerate(parents):
            if p >= 0:
                self.children[p].append(j)
        self.subtree: list[list[int]] = [[j] for j in range(len(names))]
        for j in reversed(range(len(names))):  # parents come before children
            if parents[j] >= 0:
                self.subtree[parents[j]].extend(self.subtree[j])
        self.height = float(np.ptp(positions[:, 1])) or 1.0

    def is_below(self, joint: int, ancestor: int) -> bool:
        while joint >= 0:
            joint = self.parents[joint]
            if joint == ancestor:
                return True
        return False

    def path(self, top: int, bottom: int) -> list[int]:
        """Joints from below `top` down to `bottom` (inclusive), top excluded."""
        out = []
        while bottom != top and bottom >= 0:
            out.append(bottom)
            bottom = self.parents[bottom]
        return out[::-1]

    def with_length(self, start: int, chain: list[int]) -> list[int]:
        """`chain` without the joints that sit on the previous kept joint (no bone of their own)."""
        kept, last = [], self.pos[start]
        for j in chain:
            if np.linalg.norm(self.pos[j] - last) >= MIN_BONE_M:
                kept.append(j)
                last = self.pos[j]
        return kept

    def follow(self, start: int, score) -> list[int]:
        """From `start` down to a leaf, each step into the child whose subtree scores highest."""
        chain, j = [], start
        while self.children[j]:
            j = max(self.children[j], key=lambda c: max(score(k) for k in self.subtree[c]))
            chain.append(j)
        return chain


def _tree_shape(tree: _Tree, named: dict[str, int]) -> tuple[dict[str, int], list[str]]:
    """Limb joints, pelvis and head from the hierarchy's shape; returns what it found and what it could not."""
    pos, h = tree.pos, tree.height
    found: dict[str, int] = {}

    def goes(c: int, sign: float, ref: float) -> bool:  # the subtree of c reaches far below (−1) / above (+1)
        ys = pos[tree.subtree[c], 1]
        return bool((ys.min() < ref - 0.25 * h) if sign < 0 else (ys.max() > ref + 0.2 * h))

    pelvis = named.get("pelvis")
    if pelvis is None:
        pelvis = next((j for j in range(len(tree.names))
                       if sum(goes(c, -1, pos[j, 1]) for c in tree.children[j]) >= 2
                       and any(goes(c, +1, pos[j, 1]) for c in tree.children[j])), None)  # fmt: skip
    if pelvis is None:
        return found, ["pelvis (a joint with two leg chains going down and a spine going up)"]
    found["pelvis"] = pelvis
    y0 = pos[pelvis, 1]
    legs = sorted((c for c in tree.children[pelvis] if goes(c, -1, y0)), key=lambda c: pos[tree.subtree[c], 1].min())
    ups = sorted((c for c in tree.children[pelvis] if goes(c, +1, y0) and c not in legs),
                 key=lambda c: -pos[tree.subtree[c], 1].max())  # the spine reaches highest  # fmt: skip
    missing: list[str] = []
    chains = [tree.with_length(pelvis, [c, *tree.follow(c, lambda k: -pos[k, 1])]) for c in legs[:2]]
    forward = np.array([0.0, 0.0, 1.0])
    if len(chains) == 2 and all(len(c) >= 4 for c in chains):
        toes = sum(pos[c[3]] - pos[c[2]] for c in chains)
        toes[1] = 0.0
        if np.linalg.norm(toes) > 1e-6:
            forward = toes / np.linalg.norm(toes)
    left = np.cross([0.0, 1.0, 0.0], forward)  # Y up: the character's left
    if len(chains) == 2:
        side = np.mean(pos[tree.subtree[legs[0]]], axis=0) @ left > np.mean(pos[tree.subtree[legs[1]]], axis=0) @ left
        for name, chain in zip(("left", "right") if side else ("right", "left"), chains):
            for joint, j in zip(("hip", "knee", "ankle", "foot"), chain):
                found[f"{name}_{joint}"] = j
            if len(chain) < 4:
                missing.append(f"{name} leg chain (hip, knee, ankle, toe: {len(chain)} of 4 found)")
    else:
        missing.append(f"leg chains (2 going down from the pelvis, {len(chains)} found)")
    if not ups:
        return found, [*missing, "spine chain (going up from the pelvis)"]
    spine = [ups[0], *tree.follow(ups[0], lambda k: pos[k, 1])]  # up to the top of the head

    def lateral(c: int, b: int) -> float:  # how far the subtree of c reaches to the character's left (+) or right
        side = (pos[tree.subtree[c]] - pos[b]) @ left
        return float(side[np.argmax(np.abs(side))])

    off_spine = {b: [c for c in tree.children[b] if c not in spine] for b in spine}
    branch = next((b for b in spine if any(abs(lateral(c, b)) > 0.15 * h for c in off_spine[b])), None)
    if branch is None:
        return found, [*missing, "arm chains (branching sideways off the upper spine)"]
    for name, sign in (("left", 1.0), ("right", -1.0)):
        sideways = [c for c in off_spine[branch] if sign * lateral(c, branch) > 0.05 * h]
        chain = []
        if sideways:
            top = max(sideways, key=lambda c: sign * lateral(c, branch))
            chain = tree.with_length(branch, [top, *tree.follow(top, lambda k: np.linalg.norm(pos[k] - pos[branch]))])
        for joint, j in zip(("collar", "shoulder", "elbow", "wrist"), chain):
            found[f"{name}_{joint}"] = j
        if len(chain) < 4:
            missing.append(f"{name} arm chain (collar, shoulder, elbow, wrist: {len(chain)} of 4 found)")
    neck = tree.with_length(branch, spine[spine.index(branch) + 1 :])
    if neck:
        found["head"] = neck[-2] if len(neck) >= 3 else neck[-1]  # the last joint of 3+ is the head's top end
    else:
        missing.append("head (a chain going up from where the arms branch)")
    return found, missing


def _chain_entries(
    tree: _Tree, top: int, bottom: int, roles: tuple[str, ...], given: dict[str, Entry]
) -> dict[str, Entry]:
    """Canonical joints `roles` (spine1..3, or neck and head) spread over the rig's chain below `top` down to
    `bottom` (its last joint, the last role): a longer chain gives its first, evenly spaced and last joints, a
    shorter one folds the missing roles onto its bones ({"between": …})."""
    chain = tree.with_length(top, tree.path(top, bottom))
    if not chain:
        raise UnmappableRigError(
            [{"loc": ["rig", roles[0]], "msg": f"no joint between {tree.names[top]!r} and {tree.names[bottom]!r}"}]
        )
    n, k = len(chain), len(roles)
    if n >= k:  # first, evenly spaced, last
        picks = {role: tree.names[chain[round(i * (n - 1) / (k - 1))]] for i, role in enumerate(roles)}
        return {role: joint for role, joint in picks.items() if role not in given}
    if n == 1:  # one joint: the roles spread over the bone from `top` to it
        chain, where = [top, *chain], [(i + 1) / k for i in range(k)]
    else:  # fractional positions along the chain
        where = [i * (n - 1) / (k - 1) for i in range(k)]
    out: dict[str, Entry] = {}
    for role, s in zip(roles, where):
        if role in given:
            continue
        if abs(s - round(s)) < 1e-9:
            out[role] = tree.names[chain[round(s)]]
        else:
            a = int(s)
            out[role] = {"between": [tree.names[chain[a]], tree.names[chain[a + 1]]], "t": s - a}
    return out


def _lowest_common_ancestor(tree: _Tree, joints: list[int]) -> int:
    ancestors = []
    for j in joints:
        chain = [j]
        while tree.parents[chain[-1]] >= 0:
            chain.append(tree.parents[chain[-1]])
        ancestors.append(chain[::-1])
    common = 0
    while all(len(a) > common and a[common] == ancestors[0][common] for a in ancestors):
        common += 1
    return ancestors[0][common - 1]


def _by_names(
    names: tuple[str, ...], humanoid: dict[str, str]
) -> tuple[str, dict[str, int], dict[int, str], list[str]]:
    """(family, canonical joint → rig joint, rig joint → "spine"/"neck", warnings) from the names."""
    index = {n: i for i, n in enumerate(names)}
    if humanoid:  # VRM: bone names are the Mecanim ones
        vrm = next(f for f in name_families() if f.family == "mecanim_vrm")
        keyed, family = [(index[joint], name_key(bone)) for bone, joint in humanoid.items()], "vrm"
        roles = vrm.roles
    else:
        keys = [(j, name_key(n)) for j, n in enumerate(names)]
        best = max(name_families(), key=lambda f: sum(k in f.roles for _, k in keys))  # first wins a tie
        keyed, family, roles = keys, best.family, best.roles
    found: dict[str, int] = {}
    warnings = []
    for j, key in keyed:
        role = roles.get(key)
        if role is not None and role not in ("spine", "neck"):
            if role in found:
                warnings.append(
                    f"{role}: both {names[found[role]]!r} and {names[j]!r} match; {names[found[role]]!r} kept"
                )
            else:
                found[role] = j
    return family, found, warnings


def _check_joint_map(joint_map: dict[str, Any], names: tuple[str, ...]) -> None:
    errors = []
    for canonical, joint in joint_map.items():
        if canonical not in JOINT_INDEX:
            errors.append(
                {"loc": ["joint_map", canonical], "msg": f"not a canonical joint; they are: {', '.join(JOINT_NAMES)}"}
            )
        elif not isinstance(joint, str) or joint not in names:
            errors.append({"loc": ["joint_map", canonical], "msg": f"{joint!r} is not a joint of the rig"})
    if errors:
        raise UnmappableRigError(errors)


def map_rig(
    names: tuple[str, ...],
    parents: tuple[int, ...],
    positions: np.ndarray,
    humanoid: dict[str, str] | None = None,
    joint_map: dict[str, str] | None = None,
) -> RigMapping:
    """Map a rig (parents before children, `positions` (J, 3) rest positions in metres, Y up) onto the canonical
    joints. `humanoid`: VRM humanBones (bone → joint); `joint_map`: the user's {canonical: joint} overrides."""
    joint_map = dict(joint_map or {})
    _check_joint_map(joint_map, names)
    tree = _Tree(tuple(names), tuple(parents), np.asarray(positions, dtype=np.float64))
    index = {n: i for i, n in enumerate(names)}
    family, found, warnings = _by_names(tuple(names), humanoid or {})
    decided = {role: "name" for role in found}
    for canonical, joint in joint_map.items():
        found[canonical] = index[joint]
        decided[canonical] = "joint_map"
    folds: dict[str, Entry] = {}
    for side in ("left", "right"):  # no collar joint (the upper arm hangs off the spine): fold it onto that bone
        collar, shoulder = found.get(f"{side}_collar"), found.get(f"{side}_shoulder")
        if (
            collar is None
            and shoulder is not None
            and "head" in found
            and tree.is_below(found["head"], parents[shoulder])
        ):
            folds[f"{side}_collar"] = {"between": [names[parents[shoulder]], names[shoulder]], "t": 0.5}
            decided[f"{side}_collar"] = "fold"
    missing_named = [r for r in NAMED if r not in found and r not in folds]
    if missing_named:
        shape, missing = _tree_shape(tree, {r: j for r, j in found.items() if r == "pelvis"})
        for role in missing_named:
            if role in shape:
                found[role] = shape[role]
                decided[role] = "tree"
        if len(missing_named) > len(NAMED) // 2:
            family = "tree shape"
        still = [r for r in NAMED if r not in found and r not in folds]
        if still and missing:
            raise UnmappableRigError([{"loc": ["rig"], "msg": f"not a humanoid biped: missing {', '.join(missing)}"}])
        if still:
            raise UnmappableRigError([{"loc": ["rig", r], "msg": "no joint found"} for r in still])

    problems = []
    for role in LIMBS:  # each limb joint must hang below its canonical parent
        parent = JOINT_NAMES[PARENTS[JOINT_INDEX[role]]]
        if parent in found and not tree.is_below(found[role], found[parent]):
            problems.append(
                {
                    "loc": ["rig", role],
                    "msg": f"{names[found[role]]!r} is not below {parent} ({names[found[parent]]!r})",
                }
            )
    shoulders = [found[r] for r in ("left_shoulder", "right_shoulder")]
    branch = _lowest_common_ancestor(tree, [*shoulders, found["head"]])
    if not tree.is_below(branch, found["pelvis"]) and branch != found["pelvis"]:
        problems.append({"loc": ["rig", "spine"], "msg": "the arms and the head do not branch above the pelvis"})
    if problems:
        raise UnmappableRigError(problems)

    joints: dict[str, Entry] = {**folds, **{role: names[j] for role, j in found.items()}}
    upper = joints.get("spine3")
    spine_top = index[upper] if isinstance(upper, str) else branch
    spine = _chain_entries(tree, found["pelvis"], spine_top, ("spine1", "spine2", "spine3"), joints)
    neck_top = found["head"]
    neck = _chain_entries(tree, spine_top, neck_top, ("neck", "head"), joints)
    for role, entry in {**spine, **neck}.items():
        joints[role] = entry
        decided[role] = "chain" if isinstance(entry, str) else "fold"
    folded = [r for r, how in decided.items() if how == "fold"]
    if folded:
        warnings.append(f"the rig has no joint for {', '.join(folded)}: folded into the neighbouring bone")

    mapped = {e for e in joints.values() if isinstance(e, str)}
    on_chains = set(tree.path(found["pelvis"], neck_top))
    extra = {}
    for j, name in enumerate(names):
        if name in mapped:
            continue
        if j in on_chains:
            extra[name] = "chain"
        elif "twist" in name.lower() or "roll" in name.lower():
            extra[name] = "twist"
        elif tree.is_below(found["pelvis"], j):
            extra[name] = "above_root"
        else:
            extra[name] = "held"
    ordered = {joint: joints[joint] for joint in JOINT_NAMES}
    return RigMapping(joints=ordered, family=family, decided_by={j: decided[j] for j in JOINT_NAMES},
                      extra_joints=extra, warnings=tuple(warnings))  # fmt: skip
