"""The README's grpcurl example, run as written by a client that knows only what server reflection tells it
(grpcurl is not installed here): message types from the reflected descriptors, the request from the README's
JSON, the response decoded as grpcurl would print it."""

from __future__ import annotations

import base64
import re
import shlex

import grpc
from google.protobuf import json_format
from google.protobuf.descriptor_pool import DescriptorPool
from google.protobuf.message_factory import GetMessageClass
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase

from tests.conftest import ROOT


def readme_grpcurl() -> tuple[str, str]:
    """(the -d JSON, the /package.Service/Method path) of the README's grpcurl command."""
    readme = (ROOT / "README.md").read_text()
    command = re.search(r"^grpcurl .*?(?=\|)", readme, re.M | re.S).group(0).replace("\\\n", " ")
    args = shlex.split(command)
    return args[args.index("-d") + 1], "/" + args[-1]


def test_readme_grpc_example_works_with_reflection_alone(tiny_server):
    body, method = readme_grpcurl()
    with grpc.insecure_channel(tiny_server.grpc_target) as channel:
        pool = DescriptorPool(ProtoReflectionDescriptorDatabase(channel))
        service_name, method_name = method.strip("/").split("/")
        rpc = pool.FindServiceByName(service_name).FindMethodByName(method_name)
        request_type, response_type = GetMessageClass(rpc.input_type), GetMessageClass(rpc.output_type)
        call = channel.unary_unary(
            method, request_serializer=request_type.SerializeToString, response_deserializer=response_type.FromString
        )
        response = call(json_format.Parse(body, request_type()), timeout=60)
    printed = json_format.MessageToDict(response)  # grpcurl's output: lowerCamelCase, bytes as base64
    data = base64.b64decode(printed["data"])  # `jq -r .data | base64 -d`
    assert data.startswith(b"HIERARCHY") and printed["format"] == "FORMAT_BVH"
    assert printed["seed"] == 7 and printed["frames"] == 80  # seed is a uint32 (a JSON number); 4 s at 20 fps
