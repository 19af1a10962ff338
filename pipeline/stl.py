"""Read and write STL, ASCII and binary, and merge its vertices.

An STL file is a soup of triangles. Two facts about real files shape this
module:

* A binary file may begin with the word ``solid`` (3D Slicer and many CAD
  tools write that into the 80-byte header), so the word alone does not make a
  file ASCII. The format is decided by the binary size rule first: a file of
  exactly ``84 + 50 * n`` bytes, where ``n`` is the little-endian count at bytes
  80-84, is binary unless its bytes are printable text laid out as facets.
* ASCII files come with CRLF line ends, upper-case keywords, scientific
  notation, and several ``solid ... endsolid`` blocks in one file.

The ASCII reader has a fast path (keywords removed with ``bytes.replace``,
numbers parsed by :func:`numpy.fromstring` in C) whose result is accepted only
when every keyword count matches the number of facets; otherwise the strict
line parser :func:`parse_ascii_strict` runs, which also finds the line of a
syntax error.

Vertices are merged exactly (bit-identical coordinates are one vertex), which
is what STL writers produce for shared corners; merging uses hash tables
(:func:`pandas.factorize`) rather than a sort.
"""

import os
import re

import numpy as np
import pandas as pd

from .errors import UserError, warn

#: One record of a binary STL file after the 84-byte header.
BINARY_RECORD = np.dtype(
    [("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")]
)
HEADER_BYTES = 84
_TEXT_BYTES = frozenset(b"\t\n\r\x0b\x0c") | frozenset(range(32, 127))
_ASCII_KEYWORDS = (b"endfacet", b"endloop", b"facet", b"normal", b"outer", b"loop", b"vertex")


def read_stl(path):
    """Read an STL file of either flavour.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    triangles : (n, 3, 3) float64
        Corner coordinates in the file's units, one row of three corners per
        triangle, in file order.
    fmt : str
        ``"binary"`` or ``"ascii"``.

    Raises
    ------
    UserError
        Missing, empty, truncated or malformed file, no triangles, or a
        coordinate that is NaN or infinite.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except FileNotFoundError:
        raise UserError(path, "no such file") from None
    except IsADirectoryError:
        raise UserError(path, "is a directory, not an STL file") from None
    except OSError as error:
        raise UserError(path, f"cannot be read ({error.strerror})") from None
    fmt = detect_format(data, path)
    triangles = parse_binary(data, path) if fmt == "binary" else parse_ascii(data, path)
    if len(triangles) == 0:
        raise UserError(path, f"{fmt} STL holds no triangles")
    finite = np.isfinite(triangles).all(axis=(1, 2))
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        raise UserError(
            path,
            f"{int((~finite).sum())} triangles have NaN or infinite coordinates "
            f"(first: triangle {first})",
        )
    return triangles, fmt


def detect_format(data, path="<bytes>"):
    """Decide whether ``data`` is a binary or an ASCII STL.

    Parameters
    ----------
    data : bytes
        The whole file.
    path : str
        For error messages.

    Returns
    -------
    str
        ``"binary"`` or ``"ascii"``.
    """
    if len(data) == 0:
        raise UserError(path, "file is empty")
    starts_solid = data.lstrip()[:5].lower() == b"solid"
    text = starts_solid and _looks_like_ascii_facets(data)
    if text:
        return "ascii"
    if set(data[:4096]) <= _TEXT_BYTES:
        raise UserError(path, "a text file that is not ASCII STL (it does not begin with 'solid' and facets)")
    if len(data) < HEADER_BYTES:
        raise UserError(
            path, f"{len(data)} bytes: too short for a binary STL (84-byte header) and not ASCII STL"
        )
    count = int.from_bytes(data[80:84], "little")
    expected = HEADER_BYTES + BINARY_RECORD.itemsize * count
    if len(data) < expected:
        raise UserError(
            path,
            f"truncated binary STL: the header declares {count} triangles "
            f"({expected} bytes) but the file has {len(data)} bytes",
        )
    if len(data) > expected:
        warn(f"{len(data) - expected} bytes after the {count} declared triangles ignored", path)
    return "binary"


def _looks_like_ascii_facets(data):
    """True if the first kilobytes are printable text that contains facets or ends a solid."""
    head = data[:4096]
    if not set(head) <= _TEXT_BYTES:
        return False
    lowered = head.lower()
    return b"facet" in lowered or b"endsolid" in lowered


def parse_binary(data, path="<bytes>"):
    """Triangles of a binary STL whose size :func:`detect_format` has checked.

    Returns
    -------
    (n, 3, 3) float64
    """
    count = int.from_bytes(data[80:84], "little")
    records = np.frombuffer(data, dtype=BINARY_RECORD, count=count, offset=HEADER_BYTES)
    return records["vertices"].astype(np.float64)


def parse_ascii(data, path="<bytes>"):
    """Triangles of an ASCII STL (any case, CRLF, several solids).

    Returns
    -------
    (n, 3, 3) float64
    """
    text = _drop_solid_lines(data.lower())
    facets = text.count(b"endfacet")
    expected = {
        b"facet": 2 * facets,  # in "facet normal" and in "endfacet"
        b"normal": facets,
        b"outer": facets,
        b"loop": 2 * facets,  # in "outer loop" and in "endloop"
        b"endloop": facets,
        b"vertex": 3 * facets,
    }
    if all(text.count(word) == n for word, n in expected.items()):
        for word in _ASCII_KEYWORDS:
            text = text.replace(word, b" ")
        try:
            numbers = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            numbers = None
        if numbers is not None and numbers.size == 12 * facets:
            return numbers.reshape(facets, 4, 3)[:, 1:, :].copy()
    return parse_ascii_strict(data, path)


def _drop_solid_lines(text):
    """Blank every ``solid name`` and ``endsolid name`` line (names are free text)."""
    pieces, start = [], 0
    while True:
        found = text.find(b"solid", start)
        if found < 0:
            break
        line_start = text.rfind(b"\n", 0, found) + 1
        line_end = text.find(b"\n", found)
        line_end = len(text) if line_end < 0 else line_end
        prefix = text[line_start:found].strip()
        if prefix in (b"", b"end"):
            pieces.append(text[start:line_start])
            start = line_end
        else:
            pieces.append(text[start : found + 5])
            start = found + 5
    pieces.append(text[start:])
    return b"".join(pieces)


def parse_ascii_strict(data, path="<bytes>"):
    """Line-by-line ASCII STL parser that names the line of a syntax error.

    Slow (pure Python) but exact about the grammar; it is the reference
    against which the fast path of :func:`parse_ascii` is tested.

    Returns
    -------
    (n, 3, 3) float64
    """
    grammar = ("facet", "outer", "vertex", "vertex", "vertex", "endloop", "endfacet")
    triangles, corners = [], []
    state, in_solid = 0, False
    number = 0
    for number, raw in enumerate(data.splitlines(), start=1):
        words = raw.decode("ascii", errors="replace").lower().split()
        if not words:
            continue
        key = words[0]
        if key == "solid" and state == 0 and not in_solid:
            in_solid = True
            continue
        if key == "endsolid" and state == 0 and in_solid:
            in_solid = False
            continue
        if not in_solid:
            raise UserError(path, f"ASCII STL syntax error at line {number}: {key!r} outside a solid")
        want = grammar[state]
        if key != want:
            raise UserError(
                path, f"ASCII STL syntax error at line {number}: expected {want!r}, found {key!r}"
            )
        if want == "facet":
            _expect_numbers(words, 2, ("normal",), path, number)
        elif want == "outer":
            if words[1:] != ["loop"]:
                raise UserError(path, f"ASCII STL syntax error at line {number}: expected 'outer loop'")
        elif want == "vertex":
            corners.append(_expect_numbers(words, 1, (), path, number))
        elif want == "endfacet":
            triangles.append(corners)
            corners = []
        state = (state + 1) % len(grammar)
    if state != 0 or in_solid:
        raise UserError(path, f"ASCII STL ends inside a {'facet' if state else 'solid'} at line {number}")
    return np.array(triangles, dtype=np.float64).reshape(-1, 3, 3)


def _expect_numbers(words, skip, keywords, path, number):
    if tuple(words[1:skip]) != keywords or len(words) != skip + 3:
        raise UserError(
            path, f"ASCII STL syntax error at line {number}: expected {' '.join(words[:1] + list(keywords))} and 3 numbers"
        )
    try:
        return [float(w) for w in words[skip:]]
    except ValueError:
        raise UserError(path, f"ASCII STL syntax error at line {number}: not a number in {' '.join(words)!r}") from None


def merge_vertices(triangles):
    """Merge bit-identical corners into shared vertices.

    Parameters
    ----------
    triangles : (n, 3, 3) float
        Triangle corners.

    Returns
    -------
    vertices : (m, 3) float64
        Unique corners, in order of first appearance (so the result does not
        depend on a sort).
    faces : (n, 3) int64
        Indices into ``vertices``.
    """
    corners = np.asarray(triangles).reshape(-1, 3)
    # Three hash passes instead of one sort: codes per axis, then pairs, then
    # triples; every intermediate key stays far below 2**63.
    code_x, _ = pd.factorize(corners[:, 0])
    code_y, unique_y = pd.factorize(corners[:, 1])
    code_z, unique_z = pd.factorize(corners[:, 2])
    code_xy, unique_xy = pd.factorize(code_x.astype(np.int64) * len(unique_y) + code_y)
    code_xyz, _ = pd.factorize(code_xy.astype(np.int64) * len(unique_z) + code_z)
    first = np.full(code_xyz.max() + 1, -1, dtype=np.int64)
    # Assigning in reverse leaves each slot holding its first occurrence.
    first[code_xyz[::-1]] = np.arange(len(code_xyz) - 1, -1, -1)
    vertices = corners[first].astype(np.float64)
    return vertices, code_xyz.reshape(-1, 3).astype(np.int64)


def face_normals(vertices, faces):
    """Unit normals (n, 3) by the right-hand rule; zero for degenerate faces."""
    tri = vertices[faces]
    with np.errstate(invalid="ignore", over="ignore"):
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        return np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)


def stl_bytes(vertices, faces, binary=True, header="middle-ear-pipeline binary STL", name="bone"):
    """Serialize a mesh as STL.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    binary : bool
        Binary (single precision, as the format defines) or ASCII.
    header : str
        Binary header text (at most 80 bytes; may begin with ``solid``).
    name : str
        ASCII solid name.

    Returns
    -------
    bytes
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    normals = face_normals(vertices, faces)
    if binary:
        head = header.encode("ascii")
        if len(head) > 80:
            raise ValueError("binary STL header longer than 80 bytes")
        records = np.zeros(len(faces), dtype=BINARY_RECORD)
        records["normal"] = normals
        records["vertices"] = vertices[faces]
        return head.ljust(80, b" ") + np.uint32(len(faces)).tobytes() + records.tobytes()
    rows = np.concatenate([normals, vertices[faces].reshape(-1, 9)], axis=1)
    facet = (
        "facet normal {:.9g} {:.9g} {:.9g}\n outer loop\n"
        "  vertex {:.9g} {:.9g} {:.9g}\n  vertex {:.9g} {:.9g} {:.9g}\n"
        "  vertex {:.9g} {:.9g} {:.9g}\n endloop\nendfacet\n"
    )
    body = "".join(facet.format(*row) for row in rows.tolist())
    return f"solid {name}\n{body}endsolid {name}\n".encode("ascii")


def write_stl(path, vertices, faces, binary=True, **kwargs):
    """Write a mesh to ``path`` atomically (temporary name, then rename).

    See :func:`stl_bytes` for the parameters.
    """
    from .files import write_bytes_atomic

    write_bytes_atomic(path, stl_bytes(vertices, faces, binary=binary, **kwargs))


def load_mesh(path, units="mm"):
    """Read an STL, merge its vertices and convert them to mm.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    fmt : str
    """
    from .units import mm_per_unit

    factor = mm_per_unit(units, path)
    triangles, fmt = read_stl(path)
    vertices, faces = merge_vertices(triangles)
    return vertices * factor, faces, fmt
