"""The one error for input that cannot be used (a skeleton, a request, an export): a ValueError naming every
offending field, so each entry point can report all problems at once in the same shape."""

from __future__ import annotations

from typing import Any


def describe(detail: dict[str, Any]) -> str:
    """One problem as text: "skeleton.bone_lengths.neck: must be > 0"."""
    return f"{'.'.join(map(str, detail['loc']))}: {detail['msg']}"


class InvalidInputError(ValueError):
    """`details` lists every problem as {"loc": [...], "msg": ...}; the service returns it as is (REST error
    details, gRPC BadRequest field violations). The message is `summary` followed by every problem."""

    summary = "invalid input"

    def __init__(self, details: list[dict[str, Any]]):
        self.details = details
        super().__init__(f"{self.summary}: " + "; ".join(describe(d) for d in details))
