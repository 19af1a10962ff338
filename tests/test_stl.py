"""STL reading, writing and vertex merging."""

import numpy as np
import pytest
import stl as numpy_stl
import trimesh

from pipeline.mesh import stl
from pipeline.core.errors import UserError

from conftest import SAMPLE, icosphere, torus


@pytest.fixture
def sphere():
    return icosphere(3, radius=2.0)


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def same_triangles(a, b, tol=0.0):
    return a.shape == b.shape and np.abs(a - b).max() <= tol


def test_binary_round_trip_is_float32_exact(tmp_path, sphere):
    vertices, faces = sphere
    path = tmp_path / "s.stl"
    stl.write_stl(path, vertices, faces)
    triangles, fmt = stl.read_stl(path)
    assert fmt == "binary"
    assert same_triangles(triangles, vertices[faces].astype(np.float32).astype(np.float64))
    # numpy-stl, an independent reader, sees the same file.
    assert np.array_equal(numpy_stl.mesh.Mesh.from_file(str(path)).vectors, triangles.astype(np.float32))


def test_binary_with_solid_header_is_binary(tmp_path, sphere):
    vertices, faces = sphere
    data = stl.stl_bytes(vertices, faces, header="solid exported by 3D Slicer")
    assert data.startswith(b"solid")
    triangles, fmt = stl.read_stl(write(tmp_path, "slicer.stl", data))
    assert fmt == "binary" and len(triangles) == len(faces)


def test_real_sample_files_use_all_three_flavours():
    formats = {bone: stl.read_stl(SAMPLE / f"{bone}.stl")[1] for bone in ("malleus", "incus", "stapes")}
    assert formats == {"malleus": "binary", "incus": "ascii", "stapes": "binary"}
    assert (SAMPLE / "stapes.stl").read_bytes().startswith(b"solid")


def test_ascii_variants_parse_alike(tmp_path, sphere):
    vertices, faces = sphere
    text = stl.stl_bytes(vertices, faces, binary=False).decode()
    reference, fmt = stl.read_stl(write(tmp_path, "plain.stl", text.encode()))
    assert fmt == "ascii"
    variants = {
        "crlf": text.replace("\n", "\r\n"),
        "upper": text.upper(),
        "tabs": text.replace(" ", "\t"),
    }
    for name, variant in variants.items():
        triangles, fmt = stl.read_stl(write(tmp_path, f"{name}.stl", variant.encode()))
        assert fmt == "ascii" and same_triangles(triangles, reference), name


def test_ascii_scientific_notation_and_several_solids(tmp_path):
    text = (
        "solid first part\n"
        "  facet normal 0 0 1\n    outer loop\n"
        "      vertex 0.0E+00 0 0\n      vertex 1.5e-3 0 0\n      vertex 0 2E0 -0.0\n"
        "    endloop\n  endfacet\n"
        "endsolid first part\n"
        "SOLID second\r\n"
        "FACET NORMAL 0 0 1\r\nOUTER LOOP\r\n"
        "VERTEX 1e+1 2.5E-01 +3\r\nVERTEX -1.0e-10 0 0\r\nVERTEX 7 8 9\r\n"
        "ENDLOOP\r\nENDFACET\r\nENDSOLID second\r\n"
    )
    triangles, fmt = stl.read_stl(write(tmp_path, "two.stl", text.encode()))
    expected = np.array(
        [[[0, 0, 0], [1.5e-3, 0, 0], [0, 2, 0]], [[10, 0.25, 3], [-1e-10, 0, 0], [7, 8, 9]]], dtype=float
    )
    assert fmt == "ascii" and same_triangles(triangles, expected)
    assert same_triangles(stl.parse_ascii_strict(text.encode()), expected)


def test_fast_ascii_path_equals_strict_parser(tmp_path):
    vertices, faces = torus(3.0, 1.0, 40, 20)
    data = stl.stl_bytes(vertices * 1e-3, faces, binary=False)
    assert same_triangles(stl.parse_ascii(data), stl.parse_ascii_strict(data))
    # One facet per line is valid STL too; the strict parser reads it.
    one_line = b" ".join(data.split())
    assert same_triangles(stl.parse_ascii(one_line), stl.parse_ascii_strict(data))


def test_ascii_matches_trimesh_reader(tmp_path):
    path = SAMPLE / "incus.stl"
    triangles, _ = stl.read_stl(path)
    mesh = trimesh.load(path, process=False)
    assert np.abs(triangles - mesh.triangles).max() < 1e-12


def test_merge_vertices_rebuilds_shared_corners(sphere):
    vertices, faces = sphere
    merged_vertices, merged_faces = stl.merge_vertices(vertices[faces])
    assert len(merged_vertices) == len(vertices)
    assert np.array_equal(merged_vertices[merged_faces], vertices[faces])
    # Order of first appearance: the first face's corners become vertices 0, 1, 2.
    assert merged_faces[0].tolist() == [0, 1, 2]


def test_merge_vertices_agrees_with_trimesh_on_real_bone():
    triangles, _ = stl.read_stl(SAMPLE / "malleus.stl")
    vertices, faces = stl.merge_vertices(triangles)
    mesh = trimesh.load(SAMPLE / "malleus.stl")
    assert len(vertices) == len(mesh.vertices) and len(faces) == len(mesh.faces)


def test_merge_keeps_nearby_but_distinct_points_apart():
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1e-9, 0, 0], [1, 0, 0], [0, 0, 1]]], float)
    vertices, faces = stl.merge_vertices(triangles)
    assert len(vertices) == 5


def test_ascii_writer_round_trip(tmp_path, sphere):
    vertices, faces = sphere
    path = tmp_path / "a.stl"
    stl.write_stl(path, vertices, faces, binary=False, name="ball")
    assert path.read_bytes().startswith(b"solid ball\n")
    triangles, fmt = stl.read_stl(path)
    assert fmt == "ascii"
    assert np.abs(triangles - vertices[faces]).max() < 1e-8


def test_load_mesh_converts_units(tmp_path, sphere):
    vertices, faces = sphere
    path = tmp_path / "um.stl"
    stl.write_stl(path, vertices * 1000.0, faces)
    vertices_mm, faces_mm, _ = stl.load_mesh(path, "um")
    assert np.abs(vertices_mm[faces_mm] - vertices[faces]).max() < 1e-6


# --- bad input ---------------------------------------------------------------


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        stl.read_stl(tmp_path / "nothing.stl")
    with pytest.raises(UserError, match="empty"):
        stl.read_stl(write(tmp_path, "empty.stl", b""))


def test_truncated_binary_names_the_sizes(tmp_path, sphere):
    data = stl.stl_bytes(*sphere)
    path = write(tmp_path, "cut.stl", data[:-37])
    with pytest.raises(
        UserError,
        match=r"truncated binary STL: the header declares 1280 triangles \(64084 bytes\) but the file has 64047",
    ):
        stl.read_stl(path)


def test_truncated_binary_with_solid_header(tmp_path, sphere):
    data = stl.stl_bytes(*sphere, header="solid slicer")
    with pytest.raises(UserError, match="truncated"):
        stl.read_stl(write(tmp_path, "cut.stl", data[:1000]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(tmp_path, sphere, bad):
    vertices, faces = sphere
    vertices = vertices.copy()
    vertices[faces[5, 1]] = [0.0, bad, 0.0]
    for binary in (True, False):
        path = write(tmp_path, f"bad{binary}.stl", stl.stl_bytes(vertices, faces, binary=binary))
        with pytest.raises(UserError, match="NaN or infinite"):
            stl.read_stl(path)


@pytest.mark.parametrize(
    "edit, line, what",
    [
        (lambda t: t.replace("vertex 1 0 0", "vertex 1 0", 1), 4, "'vertex' needs 3 numbers, found 'vertex'"),
        (lambda t: t.replace("vertex 1 0 0", "vertex 1 zero 0", 1), 4, "needs 3 numbers, found 'zero'"),
        (lambda t: t.replace("endloop", "endlop", 1), 7, "expected 'endloop'"),
        (lambda t: t.replace("outer loop", "outer", 1), 3, "'outer' must be followed by 'loop'"),
        (
            lambda t: t.replace("facet normal 0 0 1\nouter", "facet 0 0 1\nouter", 1),
            2,
            "'facet' must be followed by 'normal'",
        ),
        (lambda t: t.rsplit("endfacet", 1)[0], 14, "ends at line 14 where 'endfacet'"),
        (lambda t: t.replace("endsolid t", ""), 16, "no 'endsolid'"),
        (lambda t: "solid a\nendsolid a\nhello\n" + t[8:], 3, "expected 'solid'"),
    ],
)
def test_ascii_syntax_error_names_the_line(tmp_path, edit, line, what):
    good = (
        "solid t\nfacet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 0 1 0\nvertex 0 0 0\nendloop\nendfacet\n"
        "facet normal 0 0 1\nouter loop\nvertex 2 0 0\nvertex 0 2 0\nvertex 0 0 2\nendloop\nendfacet\nendsolid t\n"
    )
    assert len(stl.read_stl(write(tmp_path, "good.stl", good.encode()))[0]) == 2
    with pytest.raises(UserError, match=f"line {line}") as info:
        stl.read_stl(write(tmp_path, "bad.stl", edit(good).encode()))
    assert what in str(info.value)
    assert "\n" not in str(info.value)


def test_text_that_is_not_stl(tmp_path):
    with pytest.raises(UserError, match="not ASCII STL"):
        stl.read_stl(write(tmp_path, "notes.stl", b"these are my notes about the malleus\n" * 10))


def test_well_formed_ascii_takes_the_fast_path(monkeypatch, sphere):
    vertices, faces = sphere
    rows = vertices[faces].reshape(-1, 9)
    facet = "FACET NORMAL 0 0 1\r\n OUTER LOOP\r\n" + "  VERTEX %.12E %.12E %.12E\r\n" * 3 + " ENDLOOP\r\nENDFACET\r\n"
    data = ("SOLID x\r\n" + "".join(facet % tuple(row) for row in rows) + "ENDSOLID x\r\n").encode()
    expected = stl.parse_ascii_strict(data)
    assert same_triangles(expected, vertices[faces], tol=1e-11)

    def refuse(*_):
        raise AssertionError("strict parser used for a well-formed file")

    monkeypatch.setattr(stl, "parse_ascii_strict", refuse)
    assert same_triangles(stl.parse_ascii(data), expected)


# --- text encodings and layouts of real ASCII files ----------------------------

TWO_FACETS = (
    "solid t\nfacet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 0 1 0\nvertex 0 0 0\nendloop\nendfacet\n"
    "facet normal 0 0 1\nouter loop\nvertex 2 0 0\nvertex 0 2 0\nvertex 0 0 2\nendloop\nendfacet\nendsolid t\n"
)
TWO_TRIANGLES = np.array([[[1, 0, 0], [0, 1, 0], [0, 0, 0]], [[2, 0, 0], [0, 2, 0], [0, 0, 2]]], dtype=float)


def refuse_strict(monkeypatch):
    def refuse(*_):
        raise AssertionError("strict parser used for a well-formed file")

    monkeypatch.setattr(stl, "parse_ascii_strict", refuse)


@pytest.mark.parametrize(
    "variant",
    [
        pytest.param(lambda t: t.replace("solid t", "solid Knöchelchen").encode(), id="utf8-name"),
        pytest.param(
            lambda t: t.replace("solid t", "solid 耳小骨 øre").replace("endsolid t", "endsolid 耳小骨").encode(),
            id="utf8-names-both-ends",
        ),
        pytest.param(lambda t: b"\xef\xbb\xbf" + t.encode(), id="utf8-bom"),
        pytest.param(lambda t: ("\n\r\n   \n\t\n" + t).encode(), id="blank-lines-first"),
        pytest.param(lambda t: t.replace("solid t", "solid " + "x" * 5000).encode(), id="5000-char-name"),
        pytest.param(lambda t: t.replace("solid t", "solid " + "Amboß " * 900).encode(), id="5400-char-utf8-name"),
    ],
)
def test_ascii_in_utf8_takes_the_fast_path(tmp_path, monkeypatch, variant):
    data = variant(TWO_FACETS)
    path = write(tmp_path, "bone.stl", data)
    assert stl.detect_format(data) == "ascii"
    refuse_strict(monkeypatch)
    triangles, fmt = stl.read_stl(path)
    assert fmt == "ascii" and same_triangles(triangles, TWO_TRIANGLES)


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_ascii_saved_as_utf16_with_bom(tmp_path, encoding):
    text = TWO_FACETS.replace("solid t", "solid Knöchelchen").replace("\n", "\r\n")
    data = ("\ufeff" + text).encode(encoding) if encoding != "utf-16" else text.encode(encoding)
    assert data[:2] in (b"\xff\xfe", b"\xfe\xff")
    triangles, fmt = stl.read_stl(write(tmp_path, "wide.stl", data))
    assert fmt == "ascii" and same_triangles(triangles, TWO_TRIANGLES)


def test_utf8_named_sphere_round_trip(tmp_path, sphere):
    vertices, faces = sphere
    data = stl.stl_bytes(vertices, faces, binary=False, name="X").replace(b"solid X", "solid Knöchelchen".encode())
    assert data.count("solid Knöchelchen".encode()) == 2
    triangles, fmt = stl.read_stl(write(tmp_path, "named.stl", data))
    assert fmt == "ascii" and len(triangles) == len(faces)
    assert np.abs(triangles - vertices[faces]).max() < 1e-8


def test_binary_with_utf8_text_header_is_binary(tmp_path, sphere):
    """A header of UTF-8 text that even names facets: the body is not text, the size rule holds."""
    vertices, faces = sphere
    data = stl.stl_bytes(vertices, faces)
    header = "solid Knöchelchen facet normal endsolid".encode().ljust(80, b" ")
    data = header + data[80:]
    assert stl.detect_format(data) == "binary"
    triangles, fmt = stl.read_stl(write(tmp_path, "slicer.stl", data))
    assert fmt == "binary" and len(triangles) == len(faces)


def test_binary_body_without_newline_is_still_binary(tmp_path):
    """One triangle: 134 bytes, no line break after the 'solid' header."""
    triangles = np.array([[[1, 2, 3], [4, 5, 6], [7, 8, 9.5]]], dtype=np.float32)
    records = np.zeros(1, dtype=stl.BINARY_RECORD)
    records["vertices"] = triangles
    data = b"solid one".ljust(80, b"\0") + np.uint32(1).tobytes() + records.tobytes()
    read, fmt = stl.read_stl(write(tmp_path, "one.stl", data))
    assert fmt == "binary" and np.array_equal(read, triangles)


# --- garbage is refused with its line, by the fast and the strict parser alike ---

GARBAGE = [
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 2 0 9"), 12, "'vertex' takes 3 numbers, found a 4th, '9'"),
    (lambda t: t.replace("vertex 1 0 0", "vertex 1 0 0 7"), 4, "found a 4th, '7'"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 2 0 9 9"), 12, "found a 4th, '9'"),
    (lambda t: t.replace("normal 0 0 1", "normal 0 0 1 7", 1), 2, "'facet' takes 3 numbers, found a 4th, '7'"),
    (
        lambda t: t.replace("endfacet\nfacet", "endfacet\n123 456\nfacet"),
        9,
        "expected 'facet' or 'endsolid', found '123'",
    ),
    (lambda t: t.replace("endfacet\nfacet", "endfacet\n1 2 3 4 5\nfacet"), 9, "found '1'"),
    (lambda t: t.replace("endfacet\nfacet", "endfacet\nhello world\nfacet"), 9, "found 'hello'"),
    (lambda t: t.replace("endfacet\nfacet", "endfacet\n# 1 2\nfacet"), 9, "found '#'"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 2,5 0"), 12, "'vertex' needs 3 numbers, found '2,5'"),
    (lambda t: t.replace("normal 0 0 1", "normal 0 0,5 1", 1), 2, "'facet' needs 3 numbers, found '0,5'"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 1_0 0"), 12, "needs 3 numbers, found '1_0'"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 ٢ 0"), 12, "needs 3 numbers, found '٢'"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 2\x01 0"), 12, "control character (0x01)"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0\x1c2 0"), 12, "control character (0x1c)"),
    (lambda t: t.replace("vertex 0 2 0", "vertex 0 2\x0c0"), 12, "control character (0x0c)"),
    (lambda t: t.replace("vertex 0 2 0", "vertex\x00 0 2 0"), 12, "control character (0x00)"),
    (lambda t: t.replace("solid t", "solid t\x07"), 1, "control character (0x07)"),
    (lambda t: t.replace("vertex 0 2 0", "vertex1 0 2 0"), 12, "expected 'vertex', found 'vertex1'"),
    (lambda t: t.replace("vertex 0 2 0", "ver tex 0 2 0"), 12, "found 'ver'"),
    (
        lambda t: t.replace("facet normal 0 0 1\nouter loop\nvertex 2", "facet normal 0 0\nouter loop\nvertex 2"),
        9,
        "'facet' needs 3 numbers, found 'outer'",
    ),
]


@pytest.mark.parametrize("edit, line, what", GARBAGE)
def test_garbage_is_refused_with_its_line(tmp_path, edit, line, what):
    data = edit(TWO_FACETS).encode()
    assert stl._parse_ascii_fast(data) is None  # the fast path never vouches for garbage
    with pytest.raises(UserError, match=f"line {line}\\b") as info:
        stl.read_stl(write(tmp_path, "bad.stl", data))
    assert what in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).startswith(str(tmp_path / "bad.stl"))


def test_bytes_that_are_not_utf8_are_named(tmp_path):
    data = TWO_FACETS.replace("vertex 0 2 0", "vertex 0 2 0").encode().replace(b"solid t\n", b"solid Kn\xf6chel\n")
    with pytest.raises(UserError, match=r"not UTF-8 text: byte 0xf6 at line 1"):
        stl.read_stl(write(tmp_path, "latin1.stl", data))


def test_broken_utf16_is_one_line(tmp_path):
    data = b"\xff\xfe" + "solid t\n".encode("utf-16-le") + b"\x00\xd8" + b"a\x00" * 50  # a lone surrogate
    with pytest.raises(UserError, match="UTF-16") as info:
        stl.read_stl(write(tmp_path, "wide.stl", data))
    assert "\n" not in str(info.value)


def test_fast_path_agrees_with_strict_parser_on_edits(tmp_path):
    """Every edit of a good file: the fast path gives the strict parser's triangles, or defers to it."""
    rng = np.random.default_rng(5)
    vertices, faces = icosphere(1)
    base = stl.stl_bytes(vertices, faces, binary=False)
    tokens = [b"1", b"-", b"e", b"vertex", b"facet", b"\n", b"  ", b"1e5", b".", b"#", b"endloop", b"0,5", b"nan"]
    for _ in range(60):
        data = bytearray(base)
        for _ in range(rng.integers(1, 3)):
            at = int(rng.integers(10, len(data) - 20))
            data[at : at + int(rng.integers(0, 3))] = tokens[rng.integers(len(tokens))]
        data = bytes(data)
        fast = stl._parse_ascii_fast(data)
        if fast is None:
            continue
        assert np.array_equal(fast, stl.parse_ascii_strict(data), equal_nan=True), data  # inf: '1e5309'
