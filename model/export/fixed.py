"""Fixed-decimal text of many numbers at once, byte for byte what `"%.{decimals}f" % x` prints.

The BVH and JSON writers spend most of their time printing ~15 000–30 000 floats; Python's `%` formatting costs
about 0.2 µs a number. Here every number becomes a row of characters in one numpy array (sign, digits, point,
separator; unused cells are 0 and dropped), so the cost is a few array operations whatever the count.

Same text as `%`: the digits are x·10^d rounded correctly (the product's rounding error is recovered exactly, so
a value just below a half is not rounded up), exact halves go to the even digit, and the sign follows the sign
bit, so -0.0 and tiny negatives print as "-0.000…" like `%` does. Values too large for exact integer digits (|x|·10^d
≥ 2^52, far beyond any motion) take `%` itself.
"""

from __future__ import annotations

import numpy as np

_SPLIT = 134217729.0  # 2^27 + 1: splits a double into two halves of ≤ 26 significant bits (Veltkamp)
_FOUR_DIGITS = np.frombuffer(b"".join(b"%04d" % i for i in range(10_000)), dtype=np.uint32)  # ASCII of 0000–9999


def _rounded(magnitude: np.ndarray, decimals: int) -> np.ndarray:
    """magnitude · 10^decimals correctly rounded to int64, exact halves to even (magnitude ≥ 0, product < 2^52)."""
    scale = 10.0**decimals  # ≤ 10^7 here: at most 26 significant bits, so it needs no split
    product = magnitude * scale
    whole = np.floor(product)
    n = (whole + (product - whole > 0.5)).astype(np.int64)
    # product − whole is exact; where it is exactly 0.5, the rounding error of the product decides (Dekker)
    ties = np.flatnonzero(product - whole == 0.5)
    if len(ties):
        m, p, w = magnitude[ties], product[ties], whole[ties]
        high = _SPLIT * m
        high = high - (high - m)
        error = (high * scale - p) + (m - high) * scale  # exact: p + error = m · 10^d
        n[ties] = w + ((error > 0) | ((error == 0) & (w % 2 == 1)))
    return n


def format_fixed(values: np.ndarray, decimals: int, after: np.ndarray) -> bytes:
    """The numbers of `values` (any shape, read flat) each printed with `decimals` decimals and followed by its
    entry of `after` (a bytes array of the same size, e.g. b" " or b"\n"), concatenated."""
    x = np.asarray(values, dtype=np.float64).ravel()
    after = np.asarray(after, dtype=np.bytes_).ravel()
    magnitude = np.abs(x)
    if not (magnitude * 10.0**decimals < 2.0**52).all():
        return b"".join(b"%.*f%s" % (decimals, v, s) for v, s in zip(x.tolist(), after.tolist(), strict=True))
    n = _rounded(magnitude, decimals)
    whole = n // 10**decimals
    groups = -(-(len(str(int(whole.max()))) + decimals) // 4)  # 4-digit groups that hold the widest number
    width = 4 * groups  # digits, zero-padded on the left
    chunks = np.empty((len(x), groups), dtype=np.int64)  # 4-digit groups, most significant first
    rest = n
    for g in range(groups - 1, 0, -1):
        rest, chunks[:, g] = np.divmod(rest, 10_000)
    chunks[:, 0] = rest
    digits = _FOUR_DIGITS[chunks].view(np.uint8).reshape(len(x), width)  # (N, width) ASCII
    # Leading zeros are dropped down to the units digit: the digit worth 10^k stays where whole ≥ 10^k.
    leading = width - decimals - 1  # digit columns left of the units digit
    digits[:, :leading] *= whole[:, None] >= 10 ** np.arange(leading, 0, -1, dtype=np.int64)

    point = 1 + width - decimals
    cells = np.zeros((len(x), point + 1 + decimals + after.itemsize), dtype=np.uint8)  # sign digits . decimals after
    cells[:, 0] = np.signbit(x) * ord("-")
    cells[:, 1:point] = digits[:, : width - decimals]
    cells[:, point] = ord(".")
    cells[:, point + 1 : point + 1 + decimals] = digits[:, width - decimals :]
    cells[:, point + 1 + decimals :] = after.view(np.uint8).reshape(len(x), -1)
    return cells[cells != 0].tobytes()


def nested_json(values: np.ndarray, decimals: int) -> bytes:
    """JSON text of a nested numeric array, e.g. [[1.000,2.000],[3.000,4.000]], with fixed decimals."""
    ndim = values.ndim
    after = np.full(values.shape, b",", dtype=f"S{2 * ndim + 1}")  # room for "]]],[[["
    for k in range(1, ndim + 1):  # after the last number of k nested arrays: close them, open the next k
        after[(Ellipsis,) + (-1,) * k] = b"]" * k + b"," + b"[" * k
    after[(-1,) * ndim] = b"]" * ndim
    return b"[" * ndim + format_fixed(values, decimals, after)
