"""Benchmark: the mode animations of stage 07, drawn once and blitted, against a full redraw of every frame.

What is measured
----------------
:func:`pipeline.report.animation.render_mode_frames` draws the still parts of a mode
animation (panes, grid, ticks and their labels, axis labels, title) once and
per frame only what moves or lies over the bodies
(``pipeline.report.animation._blitted_frames``). The peer is the former way, a full
``canvas.draw()`` of every frame (:func:`full_redraw_frames`, kept here).
Both render the same animation and must give the same pixels, frame by
frame; the printed ratio is full / blitted, best of ``--repeats``, for the
24 frames of one mode.

Scenes, both built in memory:

* OpenEar ALPHA (``raw_ct/openear-alpha``, CC BY 4.0): homogeneous bones
  (2.2 mg/mm^3) in the model frame of its stapes and landmarks, the
  human-x6 parameters; the bones decimated for drawing as stage 07 does
  (1,500 faces a bone);
* the same model drawn as inertia-equivalent ellipsoids (what gp-seed, a
  specimen without meshes, gets).

A report, not a test: exits 1 only when the pixels differ.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from shared import best_of

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.report import animation, drawing, ellipsoids  # noqa: E402


def full_redraw_frames(figure, axes, clock, frames, set_frame, scene_of=None):
    """The former rendering: every frame drawn whole (``scene_of``, the reuse of a drawn scene, ignored)."""
    rendered = []
    for k in range(frames):
        set_frame(k)
        figure.canvas.draw()
        rendered.append(np.asarray(figure.canvas.buffer_rgba())[..., :3].copy())
    return rendered


def openear_scene():
    """Bones, model input and first mode of openear-alpha with homogeneous bones."""
    from pipeline.dynamics import assembly
    from pipeline.dynamics.summary import modal_summary
    from pipeline.dynamics.model_input import build_model_input, markers_in_model_m
    from pipeline.dynamics import bodies as body_kernels
    from pipeline.anatomy import frame, markups
    from pipeline.mesh import massprops
    from pipeline.core import seed, specimen
    from pipeline.report import validation
    from pipeline.mesh.stl import load_mesh

    root = REPO / "raw_ct" / "openear-alpha"
    meshes = {bone: load_mesh(root / f"{bone}.stl")[:2] for bone in ("malleus", "incus", "stapes")}
    points = markups.read_landmarks(root / "landmarks.mrk.json")
    from pipeline.anatomy import landmark_rules

    origin, rotation, _ = frame.model_frame(*meshes["stapes"], points["KH5"], landmark_rules.stapes_head(meshes)[0])
    records = {
        bone: body_kernels.record_in_frame(massprops.mass_properties(v, f, 2.2), origin, rotation)
        for bone, (v, f) in meshes.items()
    }
    bodies = {
        name: body_kernels.model_input_body(body_kernels.to_si(body))
        for name, body in body_kernels.model_bodies(records).items()
    }
    markers = markers_in_model_m(points, {"origin_mm": origin.tolist(), "rotation_rows_xyz_in_mesh": rotation.tolist()})
    provenance = {"specimen": "benchmark", "species": "human", "parameters": "human-x6"}
    model_input = build_model_input(
        bodies, markers, dict(specimen.DEFAULTS["model"]), "human", seed.default_readings(), provenance, quiet=True
    )
    assembled = assembly.assemble(model_input)
    summary = modal_summary(assembled["M"], assembled["D"], assembled["K"], model_input)
    mode = validation.oscillatory_modes(summary)[0]
    geometry = drawing.bone_geometry(meshes, origin, rotation)
    return geometry, model_input, mode


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=24)
    args = parser.parse_args(argv)

    geometry, model_input, mode = openear_scene()
    scenes = {"OpenEar bones": geometry, "inertia ellipsoids": ellipsoids.inertia_ellipsoids(model_input)}
    blitted = animation._blitted_frames
    differing = 0
    print(f"{'scene':20} {'faces':>6} {'full s':>8} {'blitted s':>9} {'ratio':>6}  same pixels")
    for name, scene in scenes.items():

        def render():
            return animation.render_mode_frames(
                scene, model_input, mode["shape"], animation.mode_title(1, mode), frames=args.frames
            )[0]

        animation._blitted_frames = full_redraw_frames
        try:
            t_full, full = best_of(render, args.repeats)
        finally:
            animation._blitted_frames = blitted
        t_blit, new = best_of(render, args.repeats)
        same = len(full) == len(new) and all(np.array_equal(a, b) for a, b in zip(full, new))
        differing += not same
        faces = sum(len(f) for _, f in scene.values())
        print(f"{name:20} {faces:6,} {t_full:8.3f} {t_blit:9.3f} {t_full / t_blit:6.1f}  {same}")
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main())
