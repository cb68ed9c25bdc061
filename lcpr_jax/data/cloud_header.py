"""A .pcd or .ply header checked before Open3D reads the file: its point count against
what the body holds, and (.pcd) its lines' order and presence.

Open3D allocates the points its header claims and, when the body holds fewer (a
truncated file, a damaged count), prints a warning and returns the cloud anyway: the
missing points are uninitialised memory (values near 0, at the sensor), and a damaged
count of 300 million allocates 7 GB first. A .pcd header out of the format's order, or
without its sizes or count, it reads from uninitialised values: the same file gave no
points, or 167 or 342 million, from one read to the next. Each is one DataError naming
the file here.
"""

from __future__ import annotations

import struct
from pathlib import Path

from lcpr_jax.errors import DataError

# The PCD format's header order (PCL's spec: "precisely in the above order"). Open3D
# reads a header out of this order from uninitialised sizes: no points, or a count of
# hundreds of millions that changes from one read of the same file to the next.
PCD_ORDER = (
    "VERSION",
    "FIELDS",
    "SIZE",
    "TYPE",
    "COUNT",
    "WIDTH",
    "HEIGHT",
    "VIEWPOINT",
    "POINTS",
    "DATA",
)
# Headers are a few hundred bytes; a file without its end in this much is not a cloud.
MAX_HEADER_BYTES = 1 << 16
# LZF (PCD's binary_compressed) writes at least 3 bytes per 264 it restores.
MAX_LZF_RATIO = 264 / 3

PLY_TYPE_BYTES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1,
    "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


def check_cloud_header(path: Path) -> None:
    """DataError when `path` (.pcd or .ply) claims more points than its body holds, or
    (.pcd) has its header lines out of order or lacks SIZE, TYPE or a count; a header
    whose end is not found is left to Open3D (an unreadable file comes back empty)."""
    with open(path, "rb") as f:
        head = f.read(MAX_HEADER_BYTES)
    if path.suffix.lower() == ".pcd":
        _check_pcd(path, head)
    else:
        _check_ply(path, head)


def _count(path: Path, keyword: str, text: str) -> int:
    try:
        count = int(text)
    except ValueError:
        raise DataError(f"scan {path}: header {keyword} {text!r} is not a count") from None
    if count < 0:
        raise DataError(f"scan {path}: header {keyword} {count} is negative")
    return count


def _short(path: Path, claimed: int, holds: int, unit: str) -> DataError:
    return DataError(
        f"scan {path}: the header claims {claimed} points but the file holds {holds} "
        f"{unit}: truncated or damaged, expected the whole cloud"
    )


def _header_lines(head: bytes, last_keyword: bytes, prefix: bool) -> tuple[list[str], int] | None:
    """The header's lines up to and including the one that ends it, and the offset where
    the body starts; None when the header does not end within `head`."""
    offset, lines = 0, []
    while True:
        end = head.find(b"\n", offset)
        if end < 0:
            return None
        line = head[offset:end].rstrip(b"\r").strip()
        lines.append(line.decode("ascii", "replace"))
        offset = end + 1
        if line.startswith(last_keyword) if prefix else line == last_keyword:
            return lines, offset


def _body_lines(path: Path, start: int) -> int:
    """Non-blank lines from byte `start` to the end (an ASCII body: one point a line)."""
    count = 0
    with open(path, "rb") as f:
        f.seek(start)
        for line in f:
            count += bool(line.strip())
    return count


def _check_pcd(path: Path, head: bytes) -> None:
    found = _header_lines(head, b"DATA", prefix=True)
    if found is None:
        return
    lines, body = found
    fields = {}
    for line in lines:
        parts = line.split()
        if parts and not parts[0].startswith("#"):
            fields[parts[0].upper()] = parts[1:]
    _check_pcd_order(path, [k for k in fields if k in PCD_ORDER])
    claimed = _pcd_count(path, fields)
    data = (fields.get("DATA") or [""])[0].lower()
    if data == "ascii":
        holds = _body_lines(path, body)
        if holds < claimed:
            raise _short(path, claimed, holds, "lines")
        return
    try:
        sizes = [int(s) for s in fields.get("SIZE", [])]
        counts = [int(c) for c in fields.get("COUNT", ["1"] * len(sizes))]
    except ValueError:
        return  # Open3D refuses such a header itself
    point_bytes = sum(s * c for s, c in zip(sizes, counts, strict=False))
    body_bytes = path.stat().st_size - body
    if data == "binary" and point_bytes > 0 and body_bytes < claimed * point_bytes:
        raise _short(path, claimed, body_bytes // point_bytes, "(by its bytes)")
    if data == "binary_compressed" and point_bytes > 0:
        with open(path, "rb") as f:
            f.seek(body)
            sizes_field = f.read(8)
        if len(sizes_field) < 8:
            raise _short(path, claimed, 0, "(no compressed block)")
        packed, unpacked = struct.unpack("<II", sizes_field)
        if packed > body_bytes - 8 or unpacked > packed * MAX_LZF_RATIO:
            raise _short(path, claimed, 0, "(a compressed block cut short)")
        if unpacked < claimed * point_bytes:
            raise _short(path, claimed, unpacked // point_bytes, "(by its compressed block)")


def _pcd_count(path: Path, fields: dict[str, list[str]]) -> int:
    """The points a PCD header claims: POINTS, else WIDTH x HEIGHT. Open3D reads a header
    with neither, or without FIELDS, SIZE and TYPE, from uninitialised values (the same
    file gave no points, or an allocation of gigabytes, from one read to the next)."""
    lacking = [k for k in ("FIELDS", "SIZE", "TYPE") if not fields.get(k)]
    if not fields.get("POINTS") and not (fields.get("WIDTH") and fields.get("HEIGHT")):
        lacking.append("POINTS (or WIDTH and HEIGHT)")
    if lacking:
        raise DataError(
            f"scan {path}: header lacks {', '.join(lacking)} before DATA, expected a PCD "
            "header with FIELDS, SIZE, TYPE and POINTS"
        )
    if fields.get("POINTS"):
        return _count(path, "POINTS", fields["POINTS"][0])
    width = _count(path, "WIDTH", fields["WIDTH"][0])
    return width * _count(path, "HEIGHT", fields["HEIGHT"][0])


def _check_pcd_order(path: Path, keywords: list[str]) -> None:
    ranks = [PCD_ORDER.index(k) for k in keywords]
    for before, after in zip(ranks, ranks[1:], strict=False):
        if after < before:
            raise DataError(
                f"scan {path}: header line {PCD_ORDER[after]} comes after "
                f"{PCD_ORDER[before]}, expected the PCD order {' '.join(PCD_ORDER)}"
            )


def _check_ply(path: Path, head: bytes) -> None:
    found = _header_lines(head, b"end_header", prefix=False)
    if found is None:
        return
    lines, body = found
    data, claimed, vertex_bytes, in_vertex = "", None, 0, False
    for line in lines:
        parts = line.split()
        if len(parts) >= 2 and parts[0] == "format":
            data = parts[1]
        elif len(parts) >= 3 and parts[0] == "element":
            in_vertex = parts[1] == "vertex"
            if in_vertex:
                claimed = _count(path, "element vertex", parts[2])
        elif in_vertex and len(parts) >= 3 and parts[0] == "property":
            if parts[1] == "list" or parts[1] not in PLY_TYPE_BYTES:
                vertex_bytes = -1  # a vertex of varying size: no byte bound
            elif vertex_bytes >= 0:
                vertex_bytes += PLY_TYPE_BYTES[parts[1]]
    if claimed is None:
        return
    if data == "ascii":
        holds = _body_lines(path, body)
        if holds < claimed:
            raise _short(path, claimed, holds, "lines")
    elif data.startswith("binary") and vertex_bytes > 0:
        body_bytes = path.stat().st_size - body
        if body_bytes < claimed * vertex_bytes:
            raise _short(path, claimed, body_bytes // vertex_bytes, "(by its bytes)")
