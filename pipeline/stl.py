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

The ASCII reader has a fast path (two ``bytes.translate`` passes: one checks
that the keywords spell exactly a solid of facets, one leaves only the vertex
lines as rows for pandas' C reader); any file it does not vouch for goes to the
strict token parser :func:`parse_ascii_strict`, which also finds the line of a
syntax error.

Vertices are merged exactly (equal coordinates are one vertex), which is what
STL writers produce for shared corners; merging uses hash tables
(:func:`pandas.factorize`) rather than a sort.
"""

import io
import os

import numpy as np

from .errors import UserError, warn

#: One record of a binary STL file after the 84-byte header.
BINARY_RECORD = np.dtype(
    [("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")]
)
HEADER_BYTES = 84
_TEXT_BYTES = frozenset(b"\t\n\r\x0b\x0c") | frozenset(range(32, 127))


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
    from .files import read_input_bytes

    data = read_input_bytes(path, "an STL file")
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
    starts_solid = data[:1024].lstrip()[:5].lower() == b"solid"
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

    A file of one solid with one statement per line, the common case of
    large exports, takes a fast path (:func:`_parse_ascii_fast`); any other
    file, and any file the fast path does not vouch for, is read by the strict
    token parser :func:`parse_ascii_strict`, which names the line of an error.

    Returns
    -------
    (n, 3, 3) float64
    """
    triangles = _parse_ascii_fast(data)
    return triangles if triangles is not None else parse_ascii_strict(data, path)


def _parse_ascii_fast(data):
    """Triangles of a well-formed single-solid ASCII STL in C speed, or None.

    Two :meth:`bytes.translate` passes do the work. The first keeps only the
    letters other than ``e`` (lower-cased): they must spell exactly the solid
    line, ``n`` facets and the endsolid line, so any misspelt, missing or
    extra keyword sends the file to the strict parser. The second rewrites the
    text so that pandas' C reader sees only the vertex lines as rows: the
    letters ``f o s n``, which begin or follow the first letter of every
    keyword but ``vertex``, become the comment character, so ``facet
    normal``, ``outer loop``, ``solid`` and the rest of ``endloop`` and
    ``endfacet`` vanish; the other letters become spaces except ``e``, which
    exponents need and which turns ``vertex`` into two ``e`` fields before the
    three numbers. The rows must be full vertices or empty, three per facet.
    """
    first_break = data.find(b"\n")
    head = data[: first_break if first_break >= 0 else len(data)]
    end = len(data)
    while end and data[end - 1 : end].isspace():
        end -= 1
    tail = data[data.rfind(b"\n", 0, end) + 1 : end]
    prefix, suffix = (line.translate(_LOWER_LETTERS, _NOT_LETTERS_OR_E) for line in (head, tail))
    if first_break < 0 or not prefix.startswith(b"solid") or not suffix.startswith(b"ndsolid"):
        return None
    letters = data.translate(_LOWER_LETTERS, _NOT_LETTERS_OR_E)
    facets, extra = divmod(len(letters) - len(prefix) - len(suffix), len(_FACET_LETTERS))
    if extra or facets < 1 or letters != prefix + _FACET_LETTERS * facets + suffix:
        return None
    corners = _vertex_rows(data.translate(_ASCII_TO_VERTEX_ROWS))
    if corners is None:
        return None
    blank = np.isnan(corners)
    full = ~blank.any(axis=1)
    if not (full | blank.all(axis=1)).all() or full.sum() != 3 * facets:
        return None
    return corners[full].reshape(facets, 3, 3)


def _ascii_tables():
    lower = bytearray(range(256))
    to_rows = bytearray(range(256))
    for letter in b"abcdefghijklmnopqrstuvwxyz":
        lower[letter - 32] = letter
        to_rows[letter] = to_rows[letter - 32] = ord(" ")
    to_rows[ord("e")] = to_rows[ord("E")] = ord("e")
    for letter in b"fosn":
        to_rows[letter] = to_rows[letter - 32] = ord("#")
    keep = set(b"abcdfghijklmnopqrstuvwxyzABCDFGHIJKLMNOPQRSTUVWXYZ")
    return bytes(lower), bytes(b for b in range(256) if b not in keep), bytes(to_rows)


_LOWER_LETTERS, _NOT_LETTERS_OR_E, _ASCII_TO_VERTEX_ROWS = _ascii_tables()
_FACET_LETTERS = b"facet normal outer loop vertex vertex vertex endloop endfacet".translate(
    _LOWER_LETTERS, _NOT_LETTERS_OR_E
)


def _vertex_rows(text):
    """Rows (k, 3) of the last three fields of each 5-field line, NaN where missing; None if unparsable."""
    import pandas as pd  # here: see pipeline.topology

    try:
        frame = pd.read_csv(
            io.BytesIO(text), sep=r"\s+", header=None, names=range(5), usecols=[2, 3, 4],
            comment="#", dtype=np.float64, engine="c",
        )
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    return frame.to_numpy(dtype=np.float64)


def parse_ascii_strict(data, path="<bytes>"):
    """Token-by-token ASCII STL parser that names the line of a syntax error.

    Slow (pure Python) but exact about the grammar, whatever the line breaks;
    it is the reference against which the fast path of :func:`parse_ascii` is
    tested, and the fallback when the fast path does not vouch for a file.

    Returns
    -------
    (n, 3, 3) float64
    """
    tokens = _TokenStream(data)
    triangles = []
    line = 0
    for word, line in tokens:
        if word != "solid":
            raise UserError(path, f"ASCII STL syntax error at line {line}: expected 'solid', found {word!r}")
        tokens.skip_name(line, until=("facet", "endsolid"))
        for word, line in tokens:
            if word == "endsolid":
                tokens.skip_name(line, until=("solid",))
                break
            if word != "facet":
                raise UserError(path, f"ASCII STL syntax error at line {line}: expected 'facet' or 'endsolid', found {word!r}")
            _numbers(tokens, "facet", _expect(tokens, "normal", path, after=("facet", line)), path)
            _expect(tokens, "loop", path, after=("outer", _expect(tokens, "outer", path)))
            triangles.append([_numbers(tokens, "vertex", _expect(tokens, "vertex", path), path) for _ in range(3)])
            _expect(tokens, "endloop", path)
            _expect(tokens, "endfacet", path)
        else:
            raise UserError(path, f"ASCII STL ends inside a solid at line {tokens.line}: no 'endsolid'")
    return np.array(triangles, dtype=np.float64).reshape(-1, 3, 3)


class _TokenStream:
    """Lower-case words with their line numbers."""

    def __init__(self, data):
        self.lines = data.splitlines()
        self.line = 0
        self.words = []

    def __iter__(self):
        return self

    def __next__(self):
        while not self.words:
            if self.line >= len(self.lines):
                raise StopIteration
            self.words = self.lines[self.line].decode("ascii", errors="replace").split()[::-1]
            self.line += 1
        return self.words.pop().lower(), self.line

    def skip_name(self, line, until):
        """Drop the rest of ``line`` (a solid's name) up to a keyword in ``until``."""
        while self.line == line and self.words and self.words[-1].lower() not in until:
            self.words.pop()

    def next_or_end(self, path, wanted):
        try:
            return next(self)
        except StopIteration:
            raise UserError(path, f"ASCII STL ends at line {self.line} where {wanted} was expected") from None


def _expect(tokens, keyword, path, after=None):
    """Consume ``keyword``; ``after`` = (word, line) it must follow. Returns its line."""
    word, line = tokens.next_or_end(path, repr(keyword))
    if word != keyword:
        if after is None:
            where = f"at line {line}: expected {keyword!r}"
        else:
            where = f"at line {after[1]}: {after[0]!r} must be followed by {keyword!r}"
        raise UserError(path, f"ASCII STL syntax error {where}, found {word!r}")
    return line


def _numbers(tokens, keyword, line, path):
    """The three numbers after ``keyword`` (read at ``line``)."""
    values = []
    for _ in range(3):
        word, _ = tokens.next_or_end(path, f"a number after {keyword!r}")
        try:
            values.append(float(word))
        except ValueError:
            raise UserError(
                path, f"ASCII STL syntax error at line {line}: {keyword!r} needs 3 numbers, found {word!r}"
            ) from None
    return values


def merge_vertices(triangles):
    """Merge corners with equal coordinates into shared vertices.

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

    Notes
    -----
    Equal means equal as numbers (``-0.0`` is ``0.0``), which is what STL
    writers produce for shared corners. Hash passes (:func:`pandas.factorize`):
    the codes of each coordinate's values, packed 21 bits each into one int64
    per corner, then the codes of those; where a coordinate has 2**21 distinct
    values or more, the codes of (x, y) pairs (complex keys) and then of
    (code, z) pairs. Both give the same result; the first is about 1.5 times
    faster (0.45 s against 0.65 s for 3M corners).
    """
    import pandas as pd  # here: see pipeline.topology

    corners = np.asarray(triangles, dtype=np.float64).reshape(-1, 3) + 0.0
    per_axis = [pd.factorize(corners[:, k]) for k in range(3)]
    if max(len(uniques) for _, uniques in per_axis) < 1 << 21:
        key = ((per_axis[0][0].astype(np.int64) << 42) | (per_axis[1][0].astype(np.int64) << 21)
               | per_axis[2][0].astype(np.int64))
        codes, _ = pd.factorize(key)
    else:
        code_xy, _ = pd.factorize(corners[:, 0] + 1j * corners[:, 1])
        codes, _ = pd.factorize(code_xy + 1j * corners[:, 2])
    # Codes count up in order of first appearance: a corner is the first of
    # its vertex where the running maximum of the codes grows.
    running = np.maximum.accumulate(codes)
    first = np.concatenate([[True], running[1:] > running[:-1]])
    return corners[first], codes.reshape(-1, 3).astype(np.int64)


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
