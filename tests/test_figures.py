"""Figures: inertia ellipsoids in closed form, the rigid motion of a mode, reproducible PNG and GIF files."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from conftest import icosphere, random_rotation
from pipeline.report import animation, bode, drawing, ellipsoids, figure_style, mode_motion, time_plot
from pipeline.dynamics.modes import phase_normalized
from pipeline.dynamics import assembly
from pipeline.mesh.winding import winding_numbers

MM = 1e-3

#: Seed Table 4.3, MIC, as printed (kg, kg m^2): no rigid body's tensor (Iyy + Izz < Ixx).
TABLE_4_3_MIC_MASS = 5.738e-6
TABLE_4_3_MIC_INERTIA = [
    [2.726e-11, -1.246e-11, 5.68e-12],
    [-1.246e-11, 1.072e-11, -3.41e-12],
    [5.68e-12, -3.41e-12, 7.35e-12],
]

#: A small guinea-pig-like model frame geometry, mm (origin KAR, y into the vestibule).
MARKERS_MM = {
    "KAR": (0.0, 0.0, 0.0),
    "KAS": (0.05, -1.3, 0.1),
    "KS2": (0.3, -1.1, 0.0),
    "KH4": (0.3, -1.7, 0.5),
    "KH5": (-1.2, -1.5, 1.0),
    "KH6": (0.1, -2.0, 1.2),
    "KA1": (1.2, -1.4, 1.1),
    "KH7": (0.2, -2.2, -0.9),
}


def solid_ellipsoid_inertia(mass, semi_axes, rotation):
    """Inertia of a homogeneous solid ellipsoid whose semi-axis k lies along column k of ``rotation``."""
    a2, b2, c2 = np.square(semi_axes)
    principal = mass / 5.0 * np.array([b2 + c2, a2 + c2, a2 + b2])
    return rotation @ np.diag(principal) @ rotation.T


def example_input():
    """Model input (SI) with valid ellipsoidal bodies: MIC semi-axes 1.8, 0.9, 0.6 mm; stapes 0.6, 0.4, 0.3 mm."""
    rotation = random_rotation(np.random.default_rng(3))
    return {
        "bodies": {
            "MIC": {
                "mass": 6e-6,
                "center_of_mass": [0.0, -1.6 * MM, 0.7 * MM],
                "inertia": solid_ellipsoid_inertia(6e-6, np.array([1.8, 0.9, 0.6]) * MM, rotation).tolist(),
            },
            "stapes": {
                "mass": 3e-7,
                "center_of_mass": [0.0, -0.45 * MM, 0.02 * MM],
                "inertia": solid_ellipsoid_inertia(3e-7, np.array([0.6, 0.4, 0.3]) * MM, np.eye(3)).tolist(),
            },
        },
        "markers": {name: (np.array(p) * MM).tolist() for name, p in MARKERS_MM.items()},
    }


def example_shape():
    """A complex shape with a hinge rotation of the MIC and a stapes piston, turned by an arbitrary phase."""
    shape = np.array([1e-4, 2e-4, 0.0, 0.9, 0.1, -0.05, 3e-4, 0.02, -0.01]) * np.exp(0.7j)
    shape[6] *= np.exp(0.2j)  # a little damping: not all components in phase
    return shape


# --- ellipsoid of inertia ------------------------------------------------------------------


def test_ellipsoid_of_inertia_gives_back_the_semi_axes():
    rotation = random_rotation(np.random.default_rng(0))
    semi_axes = np.array([3.0, 2.0, 0.5]) * MM
    inertia = solid_ellipsoid_inertia(2.5e-6, semi_axes, rotation)
    found, axes = ellipsoids.ellipsoid_of_inertia(2.5e-6, inertia)
    np.testing.assert_allclose(found, semi_axes, rtol=1e-9)
    # Row k of axes is semi-axis k's direction: column k of the rotation, up to sign.
    np.testing.assert_allclose(np.abs(np.einsum("ki,ik->k", axes, rotation)), 1.0, rtol=1e-9)
    assert np.linalg.det(axes) == pytest.approx(1.0)


def test_ellipsoid_of_inertia_of_a_sphere_and_a_disc():
    found, _ = ellipsoids.ellipsoid_of_inertia(1.0, 0.4 * np.eye(3))  # sphere of radius 1: I = 2/5 m r^2
    np.testing.assert_allclose(found, 1.0)
    flat = solid_ellipsoid_inertia(1.0, [2.0, 1.0, 0.0], np.eye(3))  # a flat ellipse: one semi-axis 0
    np.testing.assert_allclose(ellipsoids.ellipsoid_of_inertia(1.0, flat)[0], [2.0, 1.0, 0.0], atol=1e-7)


def test_table_4_3_mic_as_printed_is_no_ellipsoid():
    with pytest.raises(ValueError, match="MIC.*rigid body"):
        ellipsoids.ellipsoid_of_inertia(TABLE_4_3_MIC_MASS, TABLE_4_3_MIC_INERTIA, what="MIC")
    given = example_input()
    given["bodies"]["MIC"]["inertia"] = TABLE_4_3_MIC_INERTIA
    with pytest.raises(ValueError, match="MIC"):
        ellipsoids.inertia_ellipsoids(given)


@pytest.mark.parametrize(
    "mass, inertia",
    [
        (0.0, np.eye(3)),  # no mass
        (1.0, [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # not symmetric
    ],
)
def test_ellipsoid_of_inertia_refuses_bad_input(mass, inertia):
    with pytest.raises(ValueError, match="stapes"):
        ellipsoids.ellipsoid_of_inertia(mass, inertia, what="stapes")


def test_ellipsoid_mesh_is_closed_outward_and_has_the_inertia():
    rotation = random_rotation(np.random.default_rng(1))
    semi_axes = np.array([3.0, 2.0, 1.0])
    vertices, faces = ellipsoids.ellipsoid_mesh([1.0, -2.0, 0.5], semi_axes, rotation.T, n=32)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert len(faces) == 4 * 32 * 31
    exact = 4.0 / 3.0 * np.pi * semi_axes.prod()
    assert 0.98 * exact < mesh.volume < exact  # an inscribed polyhedron: a little smaller, positive = outward
    np.testing.assert_allclose(mesh.center_mass, [1.0, -2.0, 0.5], atol=1e-9)
    # Its own inertia (unit density) gives back about the same semi-axes.
    found, _ = ellipsoids.ellipsoid_of_inertia(mesh.volume, mesh.moment_inertia)
    np.testing.assert_allclose(found, semi_axes, rtol=4e-3)  # faceting: measured 1.6e-3 (2026-12-14)


def test_inertia_ellipsoids_are_in_mm_at_the_centres_of_gravity():
    given = example_input()
    geometry = ellipsoids.inertia_ellipsoids(given)
    assert set(geometry) == {"MIC", "stapes"}
    for body, (vertices, _faces) in geometry.items():
        center_mm = np.asarray(given["bodies"][body]["center_of_mass"]) / MM
        np.testing.assert_allclose(vertices.mean(axis=0), center_mm, atol=1e-9)
    extent = np.linalg.norm(geometry["MIC"][0] - geometry["MIC"][0].mean(axis=0), axis=1).max()
    assert extent == pytest.approx(1.8, rel=1e-6)


# --- rigid motion of a mode -----------------------------------------------------------------


def test_pure_mic_rotation_keeps_its_axis_fixed():
    rng = np.random.default_rng(4)
    center = np.array([0.2, -1.6, 0.7]) * MM
    through = np.array(MARKERS_MM["KH5"]) * MM
    direction = np.array(MARKERS_MM["KA1"]) * MM - through
    direction /= np.linalg.norm(direction)
    theta = 0.01 * direction
    # A rotation about the line KH5-KA1 written at the centre of gravity: u = -theta x (a - c).
    shape = np.zeros(9)
    shape[0:3] = -np.cross(theta, through - center)
    shape[3:6] = theta
    on_axis = through + np.outer(rng.uniform(-2, 3, 20), direction) * MM
    np.testing.assert_allclose(mode_motion.body_motion(on_axis, "MIC", center, shape), 0.0, atol=1e-18)
    off_axis = mode_motion.body_motion(through[None] + [[0.0, 0.0, MM]], "MIC", center, shape)
    assert np.linalg.norm(off_axis) > 1e-6
    # The stapes does not move with the MIC's coordinates.
    np.testing.assert_allclose(mode_motion.body_motion(on_axis, "stapes", center, shape), 0.0)


def test_pure_stapes_piston_moves_every_stapes_point_alike():
    points = np.random.default_rng(5).normal(size=(50, 3)) * MM
    shape = np.zeros(9)
    shape[assembly.COORDINATES.index("y_stapes")] = 2e-9
    moved = mode_motion.body_motion(points, "stapes", [0.0, -0.4 * MM, 0.0], shape)
    np.testing.assert_allclose(moved, np.tile([0.0, 2e-9, 0.0], (50, 1)), atol=1e-24)
    np.testing.assert_allclose(mode_motion.body_motion(points, "MIC", [0.0, -1.6 * MM, 0.7 * MM], shape), 0.0)


def test_body_motion_agrees_with_the_model_jacobian():
    rng = np.random.default_rng(6)
    shape = rng.normal(size=9) + 1j * rng.normal(size=9)
    center = rng.normal(size=3) * MM
    points = rng.normal(size=(5, 3)) * MM
    for body in assembly.BODIES:
        expected = np.array([assembly.body_point_jacobian(body, center, p)[:3] @ shape for p in points])
        np.testing.assert_allclose(mode_motion.body_motion(points, body, center, shape), expected, rtol=1e-12)
    pairs = np.column_stack([shape.real, shape.imag]).tolist()
    np.testing.assert_allclose(
        mode_motion.body_motion(points, "MIC", center, pairs), mode_motion.body_motion(points, "MIC", center, shape)
    )


def test_phase_normalized_makes_the_largest_component_real():
    shape = example_shape()
    turned = phase_normalized(shape)
    largest = np.argmax(np.abs(shape))
    assert turned[largest].imag == 0 and turned[largest].real > 0
    np.testing.assert_allclose(np.abs(turned), np.abs(shape))
    np.testing.assert_allclose(
        phase_normalized(mode_motion.as_shape(np.column_stack([shape.real, shape.imag]))), turned
    )
    with pytest.raises(ValueError, match="9"):
        mode_motion.as_shape(np.zeros(6))


def test_auto_magnification_sets_the_largest_displacement():
    given = example_input()
    geometry = ellipsoids.inertia_ellipsoids(given)
    moved = mode_motion.drawn_displacements(geometry, given, example_shape())
    extent, _ = mode_motion.drawing_extent_mm(geometry, {k: np.array(v) / MM for k, v in given["markers"].items()})
    magnification = mode_motion.auto_magnification(moved, extent)
    largest = max(np.linalg.norm(d, axis=1).max() for d in moved.values())
    assert magnification * largest == pytest.approx(mode_motion.DISPLACEMENT_FRACTION * extent)
    with pytest.raises(ValueError, match="moves no"):
        mode_motion.auto_magnification({body: 0 * d for body, d in moved.items()}, extent)


def test_winding_number_and_opacity():
    vertices, faces = icosphere(2, radius=1.0)
    inside, outside = winding_numbers(vertices, faces, [[0.1, 0.2, -0.3], [1.5, 0.0, 0.0]])
    assert inside == pytest.approx(1.0)
    assert outside == pytest.approx(0.0, abs=1e-12)
    given = example_input()
    # The example's MIC ellipsoid (1.8 mm) does not reach the stapes centre: both opaque.
    assert animation.body_opacities(ellipsoids.inertia_ellipsoids(given), given) == {"MIC": 1.0, "stapes": 1.0}
    given["bodies"]["MIC"]["center_of_mass"] = [0.0, -1.0 * MM, 0.0]  # 0.55 mm from the stapes' centre
    opacities = animation.body_opacities(ellipsoids.inertia_ellipsoids(given), given)
    assert opacities == {"MIC": animation.ENCLOSING_OPACITY, "stapes": 1.0}


def test_bone_geometry_groups_decimates_and_moves_to_the_model_frame():
    big_v, big_f = icosphere(4, radius=1.0)  # 5120 faces
    small_v, small_f = icosphere(1, radius=0.5)
    origin = np.array([1.0, 2.0, 3.0])
    rotation = random_rotation(np.random.default_rng(7)).T
    bones = {
        "malleus": (big_v + origin, big_f),
        "incus": (small_v + origin + 2.0, small_f),
        "stapes": (small_v + origin, small_f),
    }
    geometry = drawing.bone_geometry(bones, origin, rotation, target_faces=1000)
    assert set(geometry) == {"MIC", "stapes"}
    vertices, faces = geometry["MIC"]
    assert len(faces) <= 1100 + len(small_f)
    assert faces.max() == len(vertices) - 1
    np.testing.assert_allclose(geometry["stapes"][0], small_v @ rotation.T, atol=1e-12)
    with pytest.raises(ValueError, match="unknown bone"):
        drawing.bone_geometry({"femur": (small_v, small_f)}, origin, rotation)
    # The animation decimates a full-resolution body itself; a small one passes unchanged.
    drawn = drawing.drawable({"MIC": (big_v, big_f), "stapes": (small_v, small_f)}, max_faces=1000)
    assert len(drawn["MIC"][1]) <= 1100 and drawn["stapes"][1].shape == small_f.shape


# --- files ---------------------------------------------------------------------------------


def assert_same_bytes_twice(write, path):
    write(path)
    first = path.read_bytes()
    write(path)
    assert path.read_bytes() == first
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_bode_plot_is_a_reproducible_png(tmp_path, monkeypatch):
    frequencies = np.logspace(2, 4, 200)
    w = 2 * np.pi * frequencies
    umbo = 1.0 / (50.0 - w**2 * 1e-5 + 1j * w * 2e-3)
    responses = {"m/N": {"umbo displacement per N": umbo}, "m/(s*Pa)": {"umbo velocity per Pa": 1j * w * umbo * 24e-6}}
    reference = {
        "frequency_hz": 1000.0,
        "value": 1e-4,
        "low": 3e-5,
        "high": 3e-4,
        "unit": "m/(s*Pa)",
        "label": "a measurement",
    }
    drawn = {}

    def capture(figure, path, dpi):
        drawn["axes"] = figure.axes
        return original(figure, path, dpi)

    original = bode.save_png
    monkeypatch.setattr(bode, "save_png", capture)
    path = tmp_path / "bode.png"
    assert_same_bytes_twice(lambda p: bode.bode_plot(p, frequencies, responses, "example", [reference]), path)
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (640, 800)
        assert "Software" not in image.info
    # What is drawn is the physics given: the lines are |H| and its phase; the one-mass resonance
    # 1 / (k - m w^2 + i c w), k = 50 N/m, m = 1e-5 kg, is at f_n = sqrt(k / m) / (2 pi) = 355.9 Hz, where the
    # plotted phase passes -90 degrees and the magnitude line peaks (at w^2 = k/m - c^2 / (2 m^2)).
    magnitude, velocity, phase = drawn["axes"]
    x, y = magnitude.get_lines()[0].get_data()
    np.testing.assert_array_equal(x, frequencies)
    np.testing.assert_allclose(y, np.abs(umbo), rtol=1e-15)
    f_n = np.sqrt(50.0 / 1e-5) / (2 * np.pi)
    peak = np.sqrt(50.0 / 1e-5 - 2e-3**2 / (2 * 1e-5**2)) / (2 * np.pi)
    assert abs(np.log(x[np.argmax(y)] / peak)) <= np.log(frequencies[1] / frequencies[0])  # one grid step
    px, py = phase.get_lines()[0].get_data()
    assert np.interp(np.log(f_n), np.log(px), py) == pytest.approx(-90.0, abs=1.0)  # interpolation on the grid
    assert py[0] == pytest.approx(np.degrees(np.angle(umbo[0])), abs=1e-9) and py[-1] < -170
    marker = next(l for l in velocity.lines if l.get_marker() == "o").get_data()  # the measured point, own panel
    assert list(marker[0]) == [1000.0] and list(marker[1]) == [1e-4]
    with pytest.raises(ValueError, match="shape"):
        bode.bode_plot(tmp_path / "bad.png", frequencies, {"m": {"x": umbo[:-1]}}, "bad")
    with pytest.raises(ValueError, match="no panel"):
        bode.bode_plot(tmp_path / "bad.png", frequencies, responses, "bad", [{**reference, "unit": "Pa"}])


def test_time_plot_is_a_reproducible_png(tmp_path):
    t = np.linspace(0.0, 5e-3, 400)
    series = {"umbo": 8e-9 * np.sin(2e3 * np.pi * t), "stapes footplate": 4e-9 * np.sin(2e3 * np.pi * t - 0.3)}
    path = tmp_path / "time.png"
    steady = {"umbo": 8e-9, "stapes footplate": 4e-9 * np.exp(0.3j)}
    assert_same_bytes_twice(lambda p: time_plot.time_plot(p, t, series, "example", steady=steady), path)
    with Image.open(path) as image:
        assert image.format == "PNG" and image.size == (640, 400)
    time_plot.time_plot(tmp_path / "plain.png", t, series, "example")
    with pytest.raises(ValueError, match="not in series"):
        time_plot.time_plot(tmp_path / "bad.png", t, series, "example", steady={"incus": 1e-9})


def test_mode_animation_is_a_reproducible_gif(tmp_path):
    given = example_input()
    geometry = ellipsoids.inertia_ellipsoids(given, n=8)
    path = tmp_path / "mode.gif"
    used = []
    assert_same_bytes_twice(
        lambda p: used.append(
            animation.mode_animation(p, geometry, given, example_shape(), "mode 1: 2,000 Hz", frames=6, fps=12)
        ),
        path,
    )
    with Image.open(path) as image:
        assert image.format == "GIF" and image.n_frames == 6 and image.size == (400, 400)
        image.seek(3)  # half a period: the other extreme
    assert used[0] == used[1] > 0
    fixed = animation.mode_animation(
        tmp_path / "fixed.gif", geometry, given, example_shape(), "m", magnification=2.0, frames=4
    )
    assert fixed == 2.0


def _full_redraw_frames(figure, axes, clock, frames, set_frame, scene_of=None):
    """Every frame drawn whole, as matplotlib would without blitting or reuse."""
    rendered = []
    for k in range(frames):
        set_frame(k)
        figure.canvas.draw()
        rendered.append(np.asarray(figure.canvas.buffer_rgba())[..., :3].copy())
    return rendered


def test_blitted_and_mirrored_frames_are_the_pixels_of_a_full_redraw(monkeypatch):
    # Frames 1 and 3 of 4 share their bodies' places (cos is even) and reuse one drawn scene; the
    # phase text is drawn anew on it. A full canvas.draw() of every frame is the independent render.
    given = example_input()
    geometry = ellipsoids.inertia_ellipsoids(given, n=6)
    fast, _ = animation.render_mode_frames(geometry, given, example_shape(), "mode 1", frames=4)
    monkeypatch.setattr(animation, "_blitted_frames", _full_redraw_frames)
    full, _ = animation.render_mode_frames(geometry, given, example_shape(), "mode 1", frames=4)
    assert len(fast) == len(full) == 4
    for k, (a, b) in enumerate(zip(fast, full)):
        assert np.array_equal(a, b), f"frame {k}: {np.count_nonzero((a != b).any(axis=2))} pixels differ"
    # the mirrored pair differs only in the phase text (bottom right corner), frames 1 and 2 in the bodies
    differing = np.argwhere((full[1] != full[3]).any(axis=2))
    assert len(differing) and differing[:, 0].min() > 0.9 * full[1].shape[0]
    assert differing[:, 1].min() > 0.6 * full[1].shape[1]
    assert np.count_nonzero((full[1] != full[2]).any(axis=2)) > 20 * len(differing)


def test_the_title_names_the_magnification():
    given = example_input()
    frames, magnification = animation.render_mode_frames(
        ellipsoids.inertia_ellipsoids(given, n=6), given, example_shape(), "mode 1", magnification=23456.0, frames=2
    )
    assert len(frames) == 2 and frames[0].shape == (400, 400, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # the bodies moved
    assert figure_style.short_number(23456.0) == "2.3e4"
    assert figure_style.short_number(0.38) == "0.38" and figure_style.short_number(15.0) == "15"
    assert figure_style.short_number(2.5e-4) == "2.5e-4"


def test_modes_animations_writes_one_gif_per_mode(tmp_path):
    given = example_input()
    geometry = ellipsoids.inertia_ellipsoids(given, n=6)
    modes = [
        {
            "shape": np.column_stack([example_shape().real, example_shape().imag]).tolist(),
            "natural_frequency_hz": 2100.0,
            "label": "stapes piston + MIC hinge about KH5-KA1",
        },
        {
            "shape": list(np.eye(9)[6]),
            "natural_frequency_hz": 5200.0,
            "classification": {"label": "stapes piston"},
            "damping_ratio": 0.3,
        },
        {"shape": list(np.eye(9)[0]), "natural_frequency_hz": 9000.0, "label": "not drawn"},
    ]
    written = animation.modes_animations(tmp_path, geometry, given, modes, n=2, frames=3)
    assert [w["path"].name for w in written] == ["mode_1.gif", "mode_2.gif"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mode_1.gif", "mode_2.gif"]
    for entry in written:
        with Image.open(entry["path"]) as image:
            assert image.n_frames == 3
    assert animation.mode_title(2, modes[1]) == "mode 2: 5,200 Hz, damping ratio 0.3\nstapes piston"


def test_landmark_picture_names_each_bone_colour_and_its_axes_in_mm(tmp_path):
    from matplotlib.colors import to_hex

    from conftest import box
    from pipeline.report import landmark_pictures

    # Three boxes for the bones, in mm, around the example landmarks; the frame's axes are the mesh's.
    meshes = {
        "malleus": box((1.0, 0.6, 2.4), (-0.3, -1.8, 0.2)),
        "incus": box((1.8, 0.6, 1.0), (0.7, -1.5, 1.0)),
        "stapes": box((1.0, 1.2, 0.5), (0.2, -0.6, 0.0)),
    }
    frame = {"posterior": np.eye(3)[0], "medial": np.eye(3)[1], "superior": np.eye(3)[2], "origin_mm": np.zeros(3)}
    scene = landmark_pictures.picture_scene(meshes, {k: np.array(v) for k, v in MARKERS_MM.items()}, frame)
    figure = landmark_pictures.view_figure(scene, landmark_pictures.VIEWS["lateral"], "example")
    (legend,) = figure.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts[:3] == ["malleus", "incus", "stapes"]
    assert {"landmark, visible", "landmark, behind bone", "hinge axis KH5-KA1"} <= set(texts)
    for patch, bone in zip(legend.get_patches(), ("malleus", "incus", "stapes")):
        assert to_hex(patch.get_facecolor()) == landmark_pictures.COLORS[bone]  # the colour the bone is drawn in
    (axes,) = figure.axes
    # A lateral view looks along -medial: the medial axis has no ticks, the other two are labelled in mm.
    assert axes.get_xlabel() == "posterior (mm)" and axes.get_zlabel() == "superior (mm)"
    paths = landmark_pictures.draw(
        meshes,
        {k: np.array(v) for k, v in MARKERS_MM.items()},
        frame,
        tmp_path,
        views={"lateral": landmark_pictures.VIEWS["lateral"]},
    )
    first = paths[0].read_bytes()
    landmark_pictures.draw(
        meshes,
        {k: np.array(v) for k, v in MARKERS_MM.items()},
        frame,
        tmp_path,
        views={"lateral": landmark_pictures.VIEWS["lateral"]},
    )
    assert paths[0].read_bytes() == first  # reproducible bytes
