"""Auth that fails closed: every protected route (taken from the app) refuses a missing or wrong key, jobs
belong to the key that made them, per-key quotas answer 429 quota_exceeded, keys rotate without a restart and
a server without keys listens on loopback only."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest
from fastapi.routing import APIRoute
from svc_fakes import SlowPipeline, wait_until

from omniskel.service.page import PAGE_PATHS
from omniskel.service.rest import create_app
from omniskel.service.settings import PROBE_PATHS

BODY = {"text": "a person walks", "duration_s": 2.0, "seed": 2, "format": "json"}
A, B = {"Authorization": "Bearer key-a"}, {"Authorization": "Bearer key-b"}


def test_every_protected_route_refuses_missing_and_wrong_keys(start_server, tiny_pipeline):
    server = start_server(pipeline=tiny_pipeline, warmup=False, api_keys=["key-a", "key-b"])
    routes = [r for r in create_app(server.server.runtime).routes if isinstance(r, APIRoute)]
    open_paths = {*PROBE_PATHS.values(), *PAGE_PATHS}
    protected = [r for r in routes if r.path not in open_paths]
    assert len(protected) >= 10  # generate, the four job routes, the catalogue
    with server.client() as c:
        for route in protected:
            path = route.path.replace("{job_id}", "some-job")
            for method in route.methods:
                for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "key-a"}):
                    r = c.request(method, path, json=BODY, headers=headers)
                    assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized", (method, path)
        for path in PROBE_PATHS.values():
            assert c.get(path).status_code == 200
        for path in PAGE_PATHS:  # open, and static: the page's own API calls need the key
            page = c.get(path)
            assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")


def test_jobs_belong_to_their_key_and_quotas_answer_429(start_server, tiny_pipeline):
    gate = threading.Event()
    knobs = {"api_keys": ["key-a", "key-b"], "max_concurrent_per_key": 1, "max_jobs": 4, "max_queue_share": 0.5}
    server = start_server(pipeline=SlowPipeline(tiny_pipeline, gate=gate), warmup=False, max_wait_ms=0, **knobs)
    pool = ThreadPoolExecutor(2)
    with server.client() as c:
        url = c.post("/v1/jobs", json=BODY, headers=A).json()["status_url"]
        assert c.get(url, headers=A).status_code == 200
        for method, path in (("GET", url), ("GET", url + "/result"), ("DELETE", url)):
            r = c.request(method, path, headers=B)
            assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
        assert c.post("/v1/jobs", json=BODY, headers=A).status_code == 202
        share = c.post("/v1/jobs", json=BODY, headers=A)  # 2 of max_jobs 4 unfinished: A's share is used up
        assert share.status_code == 429 and share.json()["error"]["code"] == "quota_exceeded"
        assert c.post("/v1/jobs", json=BODY, headers=B).status_code == 202

        first = pool.submit(c.post, "/v1/generate", json=BODY, headers=A)
        wait_until(lambda: server.server.runtime.inflight.get(server.server.runtime.owner_of("Bearer key-a")) == 1)
        again = c.post("/v1/generate", json=BODY, headers=A)
        assert again.status_code == 429 and again.json()["error"]["code"] == "quota_exceeded"
        other = pool.submit(c.post, "/v1/generate", json=BODY, headers=B)
        gate.set()
        assert first.result().status_code == other.result().status_code == 200


def test_keys_are_re_read_when_the_key_file_changes(start_server, tiny_pipeline, tmp_path):
    keys = tmp_path / "keys"
    keys.write_text("old-key\n")
    server = start_server(pipeline=tiny_pipeline, warmup=False, api_keys_file=keys)
    with server.client() as c:
        assert c.get("/v1/formats", headers={"Authorization": "Bearer old-key"}).status_code == 200
        keys.write_text("# rotated\nnew-key\n")
        assert c.get("/v1/formats", headers={"Authorization": "Bearer old-key"}).status_code == 401
        assert c.get("/v1/formats", headers={"Authorization": "Bearer new-key"}).status_code == 200
        keys.write_text("")  # an empty key file refuses everything (fails closed)
        assert c.get("/v1/formats", headers={"Authorization": "Bearer new-key"}).status_code == 401


@pytest.mark.parametrize(("knobs", "bound"), [({}, "127.0.0.1"), ({"allow_unauthenticated": True}, "0.0.0.0")])
def test_without_keys_only_loopback_unless_allowed(start_server, tiny_pipeline, knobs, bound, caplog):
    server = start_server(pipeline=tiny_pipeline, warmup=False, ready=False, host="0.0.0.0", **knobs)
    assert server.server.host == bound
    if not knobs:
        assert any("listening on 127.0.0.1 only" in r.getMessage() for r in caplog.records)
