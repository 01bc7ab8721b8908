"""Regenerate the checked-in gRPC stubs in service/grpc_gen from proto/omniskel/v1/motion.proto.

    python -m omniskel.service.grpc_codegen          # rewrite the stubs
    python -m omniskel.service.grpc_codegen --check  # exit 1 if they are stale (tests/service run this)

Why checked in rather than built at install: the runtime image and editable installs need no grpcio-tools
and no build hook, the stubs are reviewable in diffs, and a test fails when the proto and stubs drift apart.
protoc writes `from omniskel.v1 import motion_pb2`, which would clash with our own `omniskel` package, so the
import is rewritten to a relative one.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from omniskel.model.paths import PROTO_DIR

PROTO = "omniskel/v1/motion.proto"
OUT_DIR = Path(__file__).resolve().parent / "grpc_gen"
GENERATED = ("motion_pb2.py", "motion_pb2.pyi", "motion_pb2_grpc.py")


def render_stubs() -> dict[str, str]:
    """File name → text of the stubs protoc (grpcio-tools) makes from the proto today."""
    from grpc_tools import protoc  # dev dependency: only needed to regenerate

    with tempfile.TemporaryDirectory() as tmp:
        args = [
            "protoc",
            f"-I{PROTO_DIR}",
            f"--python_out={tmp}",
            f"--pyi_out={tmp}",
            f"--grpc_python_out={tmp}",
            PROTO,
        ]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed on {PROTO_DIR / PROTO}")
        out = Path(tmp) / "omniskel" / "v1"
        stubs = {name: (out / name).read_text() for name in GENERATED}
    stubs["motion_pb2_grpc.py"] = stubs["motion_pb2_grpc.py"].replace(
        "from omniskel.v1 import motion_pb2", "from . import motion_pb2"
    )
    return stubs


def stale_files() -> list[str]:
    return [
        name
        for name, text in render_stubs().items()
        if not (OUT_DIR / name).is_file() or (OUT_DIR / name).read_text() != text
    ]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--check" in argv:
        stale = stale_files()
        for name in stale:
            print(f"stale: service/grpc_gen/{name} (run python -m omniskel.service.grpc_codegen)")
        return 1 if stale else 0
    OUT_DIR.mkdir(exist_ok=True)
    for name, text in render_stubs().items():
        (OUT_DIR / name).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
