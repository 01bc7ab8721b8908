"""Registered rigs over REST and gRPC (issue 22, API): a rig file in, its report out, generation on it with the
files read back on the user's own joints, ownership, malformed and unmappable files, a restart. Real servers,
real HTTP and gRPC clients; the rigs are made as tests/test_rig.py and tests/test_rig_motion.py make them."""

from __future__ import annotations

import json
import struct
import warnings

import grpc
import pytest
import redis
from google.rpc.error_details_pb2 import ErrorInfo
from grpc_status import rpc_status

from omniskel.model.skeleton import JOINT_NAMES, presets
from omniskel.service.grpc_gen import motion_pb2 as pb
from omniskel.service.grpc_gen import motion_pb2_grpc
from tests.test_export_formats import run_validator
from tests.test_rig import MIXAMO, Gltf, exported
from tests.test_rig_motion import bvh_z_up_centimetres, mixamo_a_pose, rebound, usd_z_up_centimetres_with_rolls

pytestmark = pytest.mark.timeout(120)
KEYS = ["key-a", "key-b"]
A, B = ({"authorization": f"Bearer {key}"} for key in KEYS)
GLTF = {"content-type": "model/gltf+json"}
BODY = {"text": "a person walks forward", "duration_s": 1.0, "seed": 3}


@pytest.fixture(scope="module")
def mixamo() -> bytes:
    """A Mixamo-named glTF in A-pose with fingers, twist and end joints and bone rolls, skinned (a valid file)."""
    return rebound(mixamo_a_pose())


@pytest.fixture
def server(start_server, tiny_pipeline):
    return start_server(pipeline=tiny_pipeline, warmup=False, api_keys=KEYS)


def register(client, data: bytes, headers: dict, **params):
    return client.post("/v1/rigs", content=data, headers=headers, params=params)


def test_register_answers_the_report_and_the_rig_belongs_to_its_key(server, mixamo):
    with server.client() as c:
        r = register(c, mixamo, {**A, **GLTF})
        assert r.status_code == 201, r.text
        report = r.json()
        assert report["rig_id"].startswith("rig_") and r.headers["location"] == f"/v1/rigs/{report['rig_id']}"
        assert report["format"] == "gltf" and report["family"] == "mixamo" and report["rest_pose"]["kind"] == "A-pose"
        assert report["mapping"]["left_ankle"] == "mixamorig:LeftFoot"  # Mixamo's names are one joint off
        assert report["mapping"]["left_shoulder"] == "mixamorig:LeftArm" and len(report["mapping"]) == 22
        assert register(c, mixamo, {**A, **GLTF}).json()["rig_id"] == report["rig_id"]  # same file, same id
        assert c.get(f"/v1/rigs/{report['rig_id']}", headers=A).json() == report
        for method in ("GET", "DELETE"):  # another key's rig does not exist for it
            other = c.request(method, f"/v1/rigs/{report['rig_id']}", headers=B)
            assert other.status_code == 404 and other.json()["error"]["code"] == "unknown_rig"
        r = c.post("/v1/generate", json={**BODY, "skeleton": {"rig_id": report["rig_id"]}, "format": "bvh"}, headers=B)
        assert r.status_code == 404 and r.json()["error"]["code"] == "unknown_rig"
        assert r.json()["error"]["details"][0]["loc"] == ["skeleton", "rig_id"]
        remapped = register(c, mixamo, {**A, **GLTF}, joint_map=json.dumps({"spine3": "mixamorig:Spine1"}))
        assert remapped.status_code == 201 and remapped.json()["rig_id"] != report["rig_id"]  # another mapping
        assert remapped.json()["mapping"]["spine3"] == "mixamorig:Spine1"
        assert c.delete(f"/v1/rigs/{report['rig_id']}", headers=A).status_code == 204
        assert c.get(f"/v1/rigs/{report['rig_id']}", headers=A).status_code == 404


def test_generate_bvh_and_glb_on_the_users_joints(server, mixamo, tmp_path):
    with warnings.catch_warnings():  # bvhio imports pyglm under its deprecated name
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio
    source = json.loads(mixamo)
    joints = [source["nodes"][n]["name"] for n in source["skins"][0]["joints"]]
    with server.client() as c:
        rig = register(c, mixamo, {**A, **GLTF}).json()["rig_id"]
        on_rig = {**BODY, "skeleton": {"rig_id": rig}}
        bvh = c.post("/v1/generate", json={**on_rig, "format": "bvh"}, headers=A)
        glb = c.post("/v1/generate", json={**on_rig, "format": "glb"}, headers=A)
        refused = c.post("/v1/generate", json={**on_rig, "format": "usda"}, headers=A)  # needs a USD rig file
        mixed = c.post("/v1/generate", json={**BODY, "skeleton": {"rig_id": rig, "preset": "child"}}, headers=A)
    assert bvh.status_code == 200 and glb.status_code == 200, (bvh.text, glb.text)
    (tmp_path / "walk.bvh").write_bytes(bvh.content)
    (tmp_path / "walk.glb").write_bytes(glb.content)
    read = {joint.Name for joint, _, _ in bvhio.readAsHierarchy(str(tmp_path / "walk.bvh")).layout()}
    assert read == set(joints) and int(bvh.headers["x-omniskel-frames"]) == 20
    (issues,) = run_validator([tmp_path / "walk.glb"])
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    length = struct.unpack_from("<I", glb.content, 12)[0]
    doc = json.loads(glb.content[20 : 20 + length])
    assert [n["name"] for n in doc["nodes"]] == [n["name"] for n in source["nodes"]]
    assert doc["meshes"] == source["meshes"] and doc["animations"][0]["name"] == "omniskel"
    assert refused.status_code == 422 and refused.json()["error"]["details"][0]["loc"] == ["format"]
    assert "usda" in refused.json()["error"]["message"]
    assert mixed.status_code == 422 and mixed.json()["error"]["details"][0]["loc"] == ["skeleton", "preset"]


def quadruped() -> bytes:
    rig = Gltf(presets()["default"]).rename({j: f"b{i}" for i, j in enumerate(JOINT_NAMES)})
    for node in rig.doc["nodes"][:22]:  # the arms hang straight down to the floor like front legs
        if node["name"] in ("b16", "b17", "b18", "b19", "b20", "b21"):
            node["translation"] = [0.0, -0.3, 0.0]
    return rig.bytes()


def test_unreadable_unmappable_untyped_and_too_large_files(server):
    glb = exported(presets()["default"], "glb")
    armless = Gltf(presets()["default"]).rename(MIXAMO).remove("LeftHand").remove("LeftForeArm").bytes()
    with server.client() as c:
        truncated = register(c, glb[: len(glb) // 2], {**A, "content-type": "model/gltf-binary"})
        animal = register(c, quadruped(), {**A, **GLTF})
        no_arm = register(c, armless, {**A, **GLTF})
        untyped = register(c, bvh_z_up_centimetres(), {**A, "content-type": "application/octet-stream"})
        typed = register(c, bvh_z_up_centimetres(), {**A, "content-type": "application/octet-stream"}, format="bvh")
        bad_map = register(c, armless, {**A, **GLTF}, joint_map="[1]")
        too_large = register(c, b" " * (32 * 1024 * 1024 + 1), {**A, **GLTF})
        generate_large = c.post("/v1/generate", content=b" " * (64 * 1024 + 1), headers={**A, **GLTF})
    assert truncated.status_code == 422 and truncated.json()["error"]["code"] == "invalid_rig_file"
    assert truncated.json()["error"]["details"][0]["loc"][0] == "rig"
    for r in (animal, no_arm):
        assert r.status_code == 422 and r.json()["error"]["code"] == "unmappable_rig", r.text
    assert "missing spine chain" in animal.json()["error"]["message"]
    assert "left arm chain" in no_arm.json()["error"]["message"]
    assert untyped.status_code == 415 and typed.status_code == 201 and typed.json()["format"] == "bvh"
    assert bad_map.status_code == 422 and bad_map.json()["error"]["details"][0]["loc"] == ["query", "joint_map"]
    assert too_large.status_code == 413 and generate_large.status_code == 413


@pytest.mark.parametrize("store", ["sqlite", "redis"])
def test_a_rig_survives_a_restart(start_server, tiny_pipeline, tmp_path, mixamo, store, request):
    knobs = {"pipeline": tiny_pipeline, "warmup": False, "api_keys": KEYS, "data_dir": tmp_path / "data"}
    if store == "redis":
        knobs["store"] = request.getfixturevalue("redis_url")
    first = start_server(**knobs)
    with first.client() as c:
        report = register(c, mixamo, {**A, **GLTF}).json()
    assert first.stop() == 0
    if store == "redis":  # kept where the jobs are, under the reserved prefix
        assert len(redis.Redis.from_url(knobs["store"]).keys("omniskel:rig:*")) == 1
    with start_server(**knobs).client() as c:
        assert c.get(f"/v1/rigs/{report['rig_id']}", headers=A).json() == report
        r = c.post("/v1/generate", json={**BODY, "skeleton": {"rig_id": report["rig_id"]}, "format": "bvh"}, headers=A)
    assert r.status_code == 200 and b"mixamorig:LeftFoot" in r.content


def test_grpc_register_get_generate_delete(server, mixamo, tmp_path):
    key_a, key_b = [("authorization", "Bearer key-a")], [("authorization", "Bearer key-b")]
    with grpc.insecure_channel(server.grpc_target) as channel:
        stub = motion_pb2_grpc.MotionServiceStub(channel)
        registered = stub.RegisterRig(pb.RegisterRigRequest(data=mixamo, format="gltf"), metadata=key_a, timeout=60)
        report = json.loads(registered.report_json)
        with server.client() as c:  # the same rig and report as REST's
            assert c.get(f"/v1/rigs/{registered.rig_id}", headers=A).json() == report
        assert report["mapping"]["left_ankle"] == "mixamorig:LeftFoot"
        got = stub.GetRig(pb.RigRequest(rig_id=registered.rig_id), metadata=key_a, timeout=60)
        assert got.rig_id == registered.rig_id and json.loads(got.report_json) == report
        request = pb.GenerateRequest(text=BODY["text"], duration_s=1.0, seed=3, format=pb.FORMAT_GLB,
                                     skeleton=pb.Skeleton(rig_id=registered.rig_id))  # fmt: skip
        glb = stub.Generate(request, metadata=key_a, timeout=60)
        (tmp_path / "walk.glb").write_bytes(glb.data)
        (issues,) = run_validator([tmp_path / "walk.glb"])
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
        length = struct.unpack_from("<I", glb.data, 12)[0]
        names = [n["name"] for n in json.loads(glb.data[20 : 20 + length])["nodes"]]
        assert names == [n["name"] for n in json.loads(mixamo)["nodes"]]
        refusals = {}
        for name, call, message in (
            ("other key", stub.GetRig, pb.RigRequest(rig_id=registered.rig_id)),
            ("other key's generate", stub.Generate, request),
            ("truncated", stub.RegisterRig, pb.RegisterRigRequest(data=mixamo[:1000], format="gltf")),
            ("quadruped", stub.RegisterRig, pb.RegisterRigRequest(data=quadruped(), format="gltf")),
            ("no format", stub.RegisterRig, pb.RegisterRigRequest(data=mixamo, format="fbx")),
            ("generate over 64 KiB", stub.Generate, pb.GenerateRequest(text="x" * (64 * 1024))),  # rigs may be larger
        ):
            with pytest.raises(grpc.RpcError) as info:
                call(message, metadata=key_b, timeout=60)
            (detail,) = [d for d in rpc_status.from_call(info.value).details if d.Is(ErrorInfo.DESCRIPTOR)]
            found = ErrorInfo()
            detail.Unpack(found)
            refusals[name] = (info.value.code(), found.reason)
        stub.DeleteRig(pb.RigRequest(rig_id=registered.rig_id), metadata=key_a, timeout=60)
        with pytest.raises(grpc.RpcError) as gone:
            stub.GetRig(pb.RigRequest(rig_id=registered.rig_id), metadata=key_a, timeout=60)
    assert refusals == {
        "other key": (grpc.StatusCode.NOT_FOUND, "unknown_rig"),
        "other key's generate": (grpc.StatusCode.NOT_FOUND, "unknown_rig"),
        "truncated": (grpc.StatusCode.INVALID_ARGUMENT, "invalid_rig_file"),
        "quadruped": (grpc.StatusCode.INVALID_ARGUMENT, "unmappable_rig"),
        "no format": (grpc.StatusCode.INVALID_ARGUMENT, "invalid_request"),
        "generate over 64 KiB": (grpc.StatusCode.RESOURCE_EXHAUSTED, "payload_too_large"),
    }
    assert gone.value.code() == grpc.StatusCode.NOT_FOUND


def test_a_usd_rig_gets_its_own_stage_back_and_no_glb(server, tmp_path):
    from pxr import Usd, UsdSkel

    data = usd_z_up_centimetres_with_rolls()
    with server.client() as c:
        report = register(c, data, {**A, "content-type": "application/octet-stream"}, format="usda").json()
        on_rig = {**BODY, "skeleton": {"rig_id": report["rig_id"]}}
        usda = c.post("/v1/generate", json={**on_rig, "format": "usda"}, headers=A)
        glb = c.post("/v1/generate", json={**on_rig, "format": "glb"}, headers=A)
    assert (report["format"], report["up_axis"], report["units"]) == ("usda", "Z", "cm")
    assert usda.status_code == 200, usda.text
    (tmp_path / "walk.usda").write_bytes(usda.content)
    stage = Usd.Stage.Open(str(tmp_path / "walk.usda"))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    (tmp_path / "rig.usda").write_bytes(data)
    source = Usd.Stage.Open(str(tmp_path / "rig.usda"))  # the rig as sent, for its joint names
    expected = UsdSkel.Skeleton(source.GetPrimAtPath("/Character/Skeleton")).GetJointNamesAttr().Get()
    assert list(skel.GetJointNamesAttr().Get()) == list(expected)
    assert stage.GetEndTimeCode() == int(usda.headers["x-omniskel-frames"]) - 1
    assert glb.status_code == 422 and "usda" in glb.json()["error"]["message"]  # a glb needs a glTF rig file
