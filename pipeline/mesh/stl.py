"""Read and write STL, ASCII and binary, and merge its vertices.

An STL file is a soup of triangles. Facts about real files shape this module:

* A binary file may begin with the word ``solid`` (3D Slicer and many CAD
  tools write that into the 80-byte header), so the word alone does not make a
  file ASCII. A file is ASCII when it is text that begins with ``solid`` and
  facets: UTF-8 (or UTF-16 with a byte-order mark) without control
  characters, which a binary body never is. Otherwise the binary size rule
  decides: a file of ``84 + 50 * n`` bytes, where ``n`` is the little-endian
  count at bytes 80-84, is binary.
* ASCII files come with a UTF-8 byte-order mark, blank lines before
  ``solid``, solid names in any script (UTF-8) and of any length, CRLF line
  ends, upper-case keywords, scientific notation, and several ``solid ...
  endsolid`` blocks in one file.

The ASCII reader has a fast path (two ``bytes.translate`` passes: one checks
that the keywords spell exactly a solid of facets and that no byte outside
the solid's first and last lines is a control character or not ASCII, one
lower-cases the text and comments out the solid's name lines, so that pandas'
C reader parses every line as keywords and numbers, five fields at most, and
refuses any other token); any file it does not vouch for goes to the strict
token parser :func:`parse_ascii_strict`, which also finds the line of a syntax
error.

Vertices are merged exactly (equal coordinates are one vertex), which is what
STL writers produce for shared corners; merging uses hash tables
(:func:`pandas.factorize`) rather than a sort.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import codecs
import csv
import io
import os
import re

import numpy as np

from ..core.errors import UserError, blame, warn
from . import triangles
from ..core.files import read_input_bytes, write_bytes_atomic
from ..core.units import mm_per_unit

if TYPE_CHECKING:
    import numpy.typing as npt

#: One record of a binary STL file after the 84-byte header.
BINARY_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
HEADER_BYTES = 84
#: Bytes that are never part of STL text: the C0 control characters other
#: than tab, line feed and carriage return, and DEL.
_CONTROL_BYTES = bytes([*range(0, 9), 11, 12, *range(14, 32), 127])
_NOT_CONTROL_BYTES = bytes(b for b in range(256) if b not in _CONTROL_BYTES)
#: How much of a file decides its format: its first line (at most
#: ``_FIRST_LINE_BYTES``, a solid's name may be long) and ``_HEAD_BYTES`` after it.
_FIRST_LINE_BYTES = 1 << 20
_HEAD_BYTES = 4096
_LEADING_SPACE = re.compile(rb"[ \t\r\n]*")
_UTF16_BOMS = (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)
#: A line that begins with a facet or the end of a solid.
_FACET_LINE = re.compile(rb"(?im)^[ \t]*(?:facet|endsolid)\b")
#: A number as STL writers print it (what C's strtod and pandas read);
#: Python's float() would also take "1_0" and digits of other scripts.
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: NaN and infinities are read, so that read_stl can name them.
_NON_FINITE = re.compile(rb"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def read_stl(path: os.PathLike | str) -> tuple[npt.NDArray[np.float64], str]:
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
    data = read_input_bytes(path, "an STL file")
    fmt = detect_format(data, path)
    triangles = parse_binary(data, path) if fmt == "binary" else parse_ascii(data, path)
    check_triangles(triangles, path, f"{fmt} STL")
    return triangles, fmt


#: The largest coordinate a mesh file may hold, in its own units: an ossicle is under 1e4 in micrometres, the
#: smallest unit read; 1e9 keeps every square, cube and fifth power of the volume integrals finite (a 1e308
#: coordinate overflowed into numpy warnings and a wrong refusal; issue 21).
COORDINATE_MAX = 1e9


def check_triangles(triangles: npt.ArrayLike, path: os.PathLike | str, what: str) -> None:
    """Refuse a mesh without triangles or with NaN or infinite coordinates.

    Parameters
    ----------
    triangles : (n, 3, 3) float
    path : str
        The file, for the message.
    what : str
        What the file is ("binary STL"), for the message.

    Raises
    ------
    UserError
    """
    if len(triangles) == 0:
        raise UserError(path, f"{what} holds no triangles")
    finite = np.isfinite(triangles).all(axis=(1, 2))
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        raise UserError(
            path,
            f"{int((~finite).sum())} triangles have NaN or infinite coordinates (first: triangle {first})",
        )
    largest = float(np.abs(triangles).max())
    if largest > COORDINATE_MAX:
        raise UserError(
            path,
            f"a coordinate of {largest:.3g} in the file's units: no ossicle in any unit reaches "
            f"{COORDINATE_MAX:g} (docs/errors.md, Limits)",
        )


def detect_format(data: bytes, path: os.PathLike | str = "<bytes>") -> str:
    """Decide whether ``data`` is a binary or an ASCII STL.

    Text that begins with ``solid`` (after blank lines and a byte-order mark)
    and names facets within its first line and the 4 kB after it, all UTF-8
    without control characters, is ASCII; else a file that holds the
    triangles its header counts is binary; else a file that begins with
    ``solid`` and has facet lines is ASCII with a defect, which the parser
    names with its line.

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
    text = _text_prefix(data, _FIRST_LINE_BYTES + _HEAD_BYTES)
    head = None if text is None else _head(text)
    starts_solid = head is not None and head[:5].lower() == b"solid"
    if starts_solid and _is_clean_text(head) and (b"facet" in head.lower() or b"endsolid" in head.lower()):
        return "ascii"
    if len(data) >= HEADER_BYTES:
        count = int.from_bytes(data[80:84], "little")
        expected = HEADER_BYTES + BINARY_RECORD.itemsize * count
        if len(data) >= expected:
            if len(data) > expected:
                warn(f"{len(data) - expected} bytes after the {count} declared triangles ignored", path)
            return "binary"
    if starts_solid and _FACET_LINE.search(head):
        return "ascii"
    if text is None:
        raise UserError(path, "begins with a UTF-16 byte-order mark but is not UTF-16 text")
    if _is_clean_text(text[:_HEAD_BYTES]):
        raise UserError(path, "a text file that is not ASCII STL (it does not begin with 'solid' and facets)")
    if len(data) < HEADER_BYTES:
        raise UserError(path, f"{len(data)} bytes: too short for a binary STL (84-byte header) and not ASCII STL")
    raise UserError(
        path,
        f"truncated binary STL: the header declares {count} triangles "
        f"({expected} bytes) but the file has {len(data)} bytes",
    )


def _text_prefix(data: bytes, size: int):
    """About the first ``size`` bytes of ``data`` as UTF-8 without a byte-order mark.

    A UTF-16 file (with its byte-order mark) is decoded; None if it does not
    decode. Other data are returned as they are: they may not be text at all.
    """
    if data.startswith(_UTF16_BOMS):
        try:
            return codecs.getincrementaldecoder("utf-16")().decode(data[: 2 * size], final=False).encode("utf-8")
        except UnicodeDecodeError:
            return None
    start = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    return data[start : start + size]


def _as_utf8(data: bytes, path: os.PathLike | str):
    """The whole of ``data`` as UTF-8 text without a byte-order mark (UTF-16 decoded)."""
    if data.startswith(codecs.BOM_UTF8):
        return data[len(codecs.BOM_UTF8) :]
    if data.startswith(_UTF16_BOMS):
        try:
            return data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as error:
            raise UserError(
                path, f"begins with a UTF-16 byte-order mark but is not UTF-16 text (byte {error.start})"
            ) from None
    return data


def _head(text: bytes):
    """The first non-blank line of ``text`` (at most ``_FIRST_LINE_BYTES``) and ``_HEAD_BYTES`` after it."""
    start = _LEADING_SPACE.match(text).end()
    first_break = text.find(b"\n", start, start + _FIRST_LINE_BYTES)
    end = start + _FIRST_LINE_BYTES if first_break < 0 else first_break
    return text[start : end + _HEAD_BYTES]


def _is_clean_text(chunk: bytes):
    """True if ``chunk`` is UTF-8 (a character cut at its end allowed) without control characters."""
    if chunk.translate(None, _NOT_CONTROL_BYTES):
        return False
    if chunk.isascii():
        return True
    try:
        codecs.getincrementaldecoder("utf-8")().decode(chunk, final=False)
    except UnicodeDecodeError:
        return False
    return True


def parse_binary(data: bytes, path: os.PathLike | str = "<bytes>") -> npt.NDArray[np.float64]:
    """Triangles of a binary STL whose size :func:`detect_format` has checked.

    Returns
    -------
    (n, 3, 3) float64
    """
    count = int.from_bytes(data[80:84], "little")
    records = np.frombuffer(data, dtype=BINARY_RECORD, count=count, offset=HEADER_BYTES)
    return records["vertices"].astype(np.float64)


def parse_ascii(data: bytes, path: os.PathLike | str = "<bytes>") -> npt.NDArray[np.float64]:
    """Triangles of an ASCII STL (UTF-8 or UTF-16, any case, CRLF, several solids).

    A file of one solid with one statement per line, the common case of
    large exports, takes a fast path (:func:`_parse_ascii_fast`); any other
    file, and any file the fast path does not vouch for, is read by the strict
    token parser :func:`parse_ascii_strict`, which names the line of an error.

    Returns
    -------
    (n, 3, 3) float64
    """
    text = _as_utf8(data, path)
    triangles = _parse_ascii_fast(text)
    return triangles if triangles is not None else parse_ascii_strict(text, path)


def _parse_ascii_fast(data: bytes):
    """Triangles of a well-formed single-solid ASCII STL in C speed, or None.

    Two :meth:`bytes.translate` passes do the work. The first keeps only the
    letters other than ``e`` (lower-cased), the control characters and the
    bytes that are not ASCII: they must spell exactly the solid line, ``n``
    facets and the endsolid line, so any misspelt, missing or extra keyword,
    and any control character or non-ASCII byte outside the solid's name lines
    (whose UTF-8 is checked), sends the file to the strict parser. The second
    lower-cases the text and turns ``s`` into pandas' comment character, so
    that the name lines vanish (``solid ...``) or leave the word ``end``; pandas'
    C reader then reads every line as at most five fields, keywords as missing
    values and anything else as a number, so a token that is neither, or a
    line of more than five fields, sends the file to the strict parser. Each
    facet must then be exactly the seven rows ``facet normal`` + 3 numbers,
    ``outer loop``, three times ``vertex`` + 3 numbers, ``endloop`` and
    ``endfacet``, and the file end in ``endsolid``: a line of junk numbers, a
    vertex of two or four numbers, or a keyword on the wrong line does not fit.
    """
    start = _LEADING_SPACE.match(data).end()
    first_break = data.find(b"\n", start)
    head = data[start : first_break if first_break >= 0 else len(data)]
    end = len(data)
    while end > start and data[end - 1 : end].isspace():
        end -= 1
    last_break = data.rfind(b"\n", start, end)
    tail = data[last_break + 1 : end]
    if first_break < 0 or last_break < first_break or not (_is_clean_text(head) and _is_clean_text(tail)):
        return None
    prefix, suffix = (line.translate(_LOWER_LETTERS, _NOT_CHECKED) for line in (head, tail))
    if not prefix.startswith(b"solid") or not suffix.startswith(b"ndsolid"):
        return None
    letters = data.translate(_LOWER_LETTERS, _NOT_CHECKED)
    facets, extra = divmod(len(letters) - len(prefix) - len(suffix), len(_FACET_LETTERS))
    if extra or facets < 1 or letters != prefix + _FACET_LETTERS * facets + suffix:
        return None
    corners = _facet_corners(data.translate(_ASCII_TO_ROWS))
    return corners if corners is not None and len(corners) == facets else None


def _ascii_tables():
    lower = bytearray(range(256))
    for letter in b"abcdefghijklmnopqrstuvwxyz":
        lower[letter - 32] = letter
    checked = set(b"abcdfghijklmnopqrstuvwxyzABCDFGHIJKLMNOPQRSTUVWXYZ") | set(_CONTROL_BYTES) | set(range(128, 256))
    to_rows = bytearray(lower)
    to_rows[ord("#")] = ord("?")  # a '#' of the file is junk, not a comment
    to_rows[ord("s")] = to_rows[ord("S")] = ord("#")
    return bytes(lower), bytes(b for b in range(256) if b not in checked), bytes(to_rows)


_LOWER_LETTERS, _NOT_CHECKED, _ASCII_TO_ROWS = _ascii_tables()
_FACET_LETTERS = b"facet normal outer loop vertex vertex vertex endloop endfacet".translate(
    _LOWER_LETTERS, b"eE \t\r\n"
)
#: The keywords of a facet as pandas sees them after _ASCII_TO_ROWS
#: ("endsolid ..." leaves "end"; "" is a missing field of a short line).
_KEYWORDS = ["facet", "normal", "outer", "loop", "vertex", "endloop", "endfacet", "end", ""]
#: Missing fields of the seven rows of a facet: normal, outer loop, 3 vertices, endloop, endfacet.
_FACET_ROWS = np.array([[1, 1, 0, 0, 0], [1, 1, 1, 1, 1]] + [[1, 0, 0, 0, 1]] * 3 + [[1, 1, 1, 1, 1]] * 2, dtype=bool)
#: Rows pandas reads at a time: 65,536 facets.
_CHUNK_ROWS = len(_FACET_ROWS) * 65536


def _facet_corners(text: bytes):
    """Corners (n, 3, 3) of the facets of rows-translated ``text``, or None if it is not exactly facets.

    pandas reads the text in chunks of whole facets (much faster than one
    frame of all rows); each chunk must be the seven rows of each facet
    (:data:`_FACET_ROWS`), the last one followed by the all-missing row of
    ``endsolid``.
    """
    import pandas as pd  # lazy: pandas (docs/design.md, Import costs)

    parts, ended = [], False
    try:
        with pd.read_csv(
            io.BytesIO(text),
            sep=r"\s+",
            header=None,
            names=range(5),
            comment="#",
            dtype=np.float64,
            na_values=_KEYWORDS,
            keep_default_na=False,
            quoting=csv.QUOTE_NONE,
            engine="c",
            chunksize=_CHUNK_ROWS,
        ) as reader:
            for chunk in reader:
                rows = chunk.to_numpy(dtype=np.float64)
                facets, extra = divmod(len(rows), len(_FACET_ROWS))
                if ended or extra > 1 or (extra == 1 and not np.isnan(rows[-1]).all()):
                    return None
                ended = extra == 1
                block = rows[: len(rows) - extra].reshape(facets, len(_FACET_ROWS), 5)
                if not (np.isnan(block) == _FACET_ROWS).all():
                    return None
                parts.append(block[:, 2:5, 1:4])
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    return np.concatenate(parts) if ended else None


def parse_ascii_strict(data: bytes | str, path: os.PathLike | str = "<bytes>") -> npt.NDArray[np.float64]:
    """Token-by-token ASCII STL parser that names the line of a syntax error.

    Slow (pure Python) but exact about the grammar, whatever the line breaks;
    it is the reference against which the fast path of :func:`parse_ascii` is
    tested, and the fallback when the fast path does not vouch for a file.
    Solid names may be any UTF-8 text; elsewhere only keywords and numbers
    as C's ``strtod`` reads them (``1.5``, ``-2E-03``; not ``1,5`` or ``1_0``).
    A control character or a byte that is not UTF-8 is an error at its line.

    Returns
    -------
    (n, 3, 3) float64
    """
    data = _as_utf8(data, path)
    _check_characters(data, path)
    tokens = _TokenStream(data)
    triangles = []
    line = 0
    for word, line in tokens:
        if word != b"solid":
            raise UserError(path, f"ASCII STL syntax error at line {line}: expected 'solid', found {_shown(word)}")
        tokens.skip_name(line, until=(b"facet", b"endsolid"))
        for word, line in tokens:
            if word == b"endsolid":
                tokens.skip_name(line, until=(b"solid",))
                break
            if word != b"facet":
                raise UserError(
                    path, f"ASCII STL syntax error at line {line}: expected 'facet' or 'endsolid', found {_shown(word)}"
                )
            _numbers(tokens, "facet", _expect(tokens, "normal", path, after=("facet", line)), path)
            _expect(tokens, "loop", path, after=("outer", _expect(tokens, "outer", path)))
            triangles.append([_numbers(tokens, "vertex", _expect(tokens, "vertex", path), path) for _ in range(3)])
            _expect(tokens, "endloop", path)
            _expect(tokens, "endfacet", path)
        else:
            raise UserError(path, f"ASCII STL ends inside a solid at line {tokens.line}: no 'endsolid'")
    return np.array(triangles, dtype=np.float64).reshape(-1, 3, 3)


def _check_characters(data: bytes, path: os.PathLike | str):
    """Refuse a control character or bytes that are not UTF-8, naming the line."""
    bad = data.translate(None, _NOT_CONTROL_BYTES)
    if bad:
        position = min(data.find(bytes([byte])) for byte in set(bad))
        raise UserError(
            path, f"ASCII STL has a control character (0x{data[position]:02x}) at line {_line_of(data, position)}"
        )
    if not data.isascii():
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as error:
            raise UserError(
                path,
                f"ASCII STL is not UTF-8 text: byte 0x{data[error.start]:02x} at line {_line_of(data, error.start)}",
            ) from None


def _line_of(data: bytes, position: int):
    """1-based line number of the byte at ``position`` (lines as :meth:`bytes.splitlines` counts them)."""
    return len(data[: position + 1].splitlines())


def _shown(word: bytes):
    """A token for a message: its text in quotes."""
    return repr(word.decode("utf-8", errors="replace"))


class _TokenStream:
    """Lower-case words (bytes, split at ASCII white space) with their line numbers."""

    def __init__(self, data: bytes) -> None:
        self.lines = data.splitlines()
        self.line = 0
        self.words = []

    def __iter__(self) -> _TokenStream:
        return self

    def __next__(self) -> tuple[bytes, int]:
        while not self.words:
            if self.line >= len(self.lines):
                raise StopIteration
            self.words = self.lines[self.line].split()[::-1]
            self.line += 1
        return self.words.pop().lower(), self.line

    def peek(self):
        """The next word and its line without consuming it, or None at the end."""
        try:
            word, line = next(self)
        except StopIteration:
            return None
        self.words.append(word)
        return word, line

    def skip_name(self, line: int, until: tuple[bytes, ...]):
        """Drop the rest of ``line`` (a solid's name) up to a keyword in ``until``."""
        while self.line == line and self.words and self.words[-1].lower() not in until:
            self.words.pop()

    def next_or_end(self, path: os.PathLike | str, wanted: str):
        try:
            return next(self)
        except StopIteration:
            raise UserError(path, f"ASCII STL ends at line {self.line} where {wanted} was expected") from None


def _expect(tokens: _TokenStream, keyword: str, path: os.PathLike | str, after: tuple[str, int] | None = None):
    """Consume ``keyword``; ``after`` = (word, line) it must follow. Returns its line."""
    word, line = tokens.next_or_end(path, repr(keyword))
    if word != keyword.encode():
        if after is None:
            where = f"at line {line}: expected {keyword!r}"
        else:
            where = f"at line {after[1]}: {after[0]!r} must be followed by {keyword!r}"
        raise UserError(path, f"ASCII STL syntax error {where}, found {_shown(word)}")
    return line


def _is_number(word: bytes):
    return _NUMBER.fullmatch(word) is not None or _NON_FINITE.fullmatch(word) is not None


def _numbers(tokens: _TokenStream, keyword: str, line: int, path: os.PathLike | str):
    """The three numbers after ``keyword`` (read at ``line``); a fourth is an error."""
    values = []
    for _ in range(3):
        word, _ = tokens.next_or_end(path, f"a number after {keyword!r}")
        if not _is_number(word):
            raise UserError(
                path, f"ASCII STL syntax error at line {line}: {keyword!r} needs 3 numbers, found {_shown(word)}"
            )
        values.append(float(word))
    following = tokens.peek()
    if following is not None and _is_number(following[0]):
        raise UserError(
            path,
            f"ASCII STL syntax error at line {following[1]}: {keyword!r} takes 3 numbers, found a 4th, {_shown(following[0])}",
        )
    return values


def merge_vertices(triangles: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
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
    import pandas as pd  # lazy: pandas (docs/design.md, Import costs)

    corners = np.asarray(triangles, dtype=np.float64).reshape(-1, 3) + 0.0
    per_axis = [pd.factorize(corners[:, k]) for k in range(3)]
    if max(len(uniques) for _, uniques in per_axis) < 1 << 21:
        key = (
            (per_axis[0][0].astype(np.int64) << 42)
            | (per_axis[1][0].astype(np.int64) << 21)
            | per_axis[2][0].astype(np.int64)
        )
        codes, _ = pd.factorize(key)
    else:
        code_xy, _ = pd.factorize(corners[:, 0] + 1j * corners[:, 1])
        codes, _ = pd.factorize(code_xy + 1j * corners[:, 2])
    # Codes count up in order of first appearance: a corner is the first of
    # its vertex where the running maximum of the codes grows.
    running = np.maximum.accumulate(codes)
    first = np.concatenate([[True], running[1:] > running[:-1]])
    return corners[first], codes.reshape(-1, 3).astype(np.int64)


def face_normals(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Unit normals (n, 3) by the right-hand rule; zero for degenerate faces."""
    return triangles.normals(vertices[faces])


def stl_bytes(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    binary: bool = True,
    header: str = "middle-ear-pipeline binary STL",
    name: str = "bone",
) -> bytes:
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


def write_stl(
    path: os.PathLike | str, vertices: npt.ArrayLike, faces: npt.ArrayLike, binary: bool = True, **kwargs: str
) -> None:
    """Write a mesh to ``path`` atomically (temporary name, then rename).

    See :func:`stl_bytes` for the parameters.
    """
    write_bytes_atomic(path, stl_bytes(vertices, faces, binary=binary, **kwargs))


def load_mesh(path: os.PathLike | str, units: str = "mm") -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], str]:
    """Read an STL, merge its vertices and convert them to mm.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    fmt : str
    """
    with blame(path):
        factor = mm_per_unit(units)
    triangles, fmt = read_stl(path)
    vertices, faces = merge_vertices(triangles)
    return vertices * factor, faces, fmt
