"""The listed mutants of the code, each of which the test suite must kill (``make mutants``).

Each mutant is one textual change of one file (applied, the named tests run,
the file restored, whatever happens). A mutant is killed when the tests fail;
the run prints the failing test that killed it and exits 1 if any mutant
survives. The list is the issue's (fairing off, refinement off, component
flip off, the missing-marker check removed, the core density used twice, the
Jacobian's cross product with its sign flipped, a square root for eq. 4.2's
cube root, the mirror of the parameter matrices off) and the project's own
for what it added since.
"""

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (name, file, original text, mutated text, tests to run). The original must occur in the file;
#: every occurrence is replaced.
MUTANTS = [
    (
        "fairing off",
        "pipeline/mesh/repair.py",
        "holefill.fill_holes(vertices, faces, loops)",
        "holefill.fill_holes(vertices, faces, loops, fair=False)",
        ["tests/test_repair.py", "tests/test_holefill.py"],
    ),
    (
        "refinement off",
        "pipeline/mesh/repair.py",
        "holefill.fill_holes(vertices, faces, loops)",
        "holefill.fill_holes(vertices, faces, loops, refine=False)",
        ["tests/test_repair.py", "tests/test_holefill.py"],
    ),
    (
        "component flip off",
        "pipeline/mesh/repair.py",
        "            faces[part] = faces[part][:, ::-1]\n",
        "            faces[part] = faces[part]\n",
        ["tests/test_repair.py"],
    ),
    (
        "missing-marker check removed",
        "pipeline/dynamics/classification.py",
        "    missing = [name for name in names if name not in markers]\n    if missing:",
        "    missing = [name for name in names if name not in markers]\n    if False:",
        ["tests/test_analysis.py"],
    ),
    (
        "core density used twice",
        "pipeline/mesh/massprops.py",
        "cortical_density * whole - (cortical_density - trabecular_density)",
        "trabecular_density * whole - (trabecular_density - trabecular_density)",
        ["tests/test_layers.py"],
    ),
    (
        "Jacobian cross product sign flipped",
        "pipeline/dynamics/assembly.py",
        "carry[:3, 3:] = -skew(arm)",
        "carry[:3, 3:] = skew(arm)",
        ["tests/test_model.py", "tests/test_model_sympy.py"],
    ),
    (
        "square root for the cube root of eq. 4.2",
        "pipeline/mesh/layers.py",
        "np.cbrt(volume_mm3)",
        "np.sqrt(volume_mm3)",
        ["tests/test_layers.py"],
    ),
    (
        "mirror of the parameter matrices off",
        "pipeline/dynamics/model_input.py",
        'parameters.element_set(provenance["parameters"], readings, mirror=mirror)',
        'parameters.element_set(provenance["parameters"], readings, mirror=False)',
        ["tests/test_earside.py"],
    ),
    # The project's own, for what came later.
    ("fit intervals at 0.5 sigma", "pipeline/inference/fit.py", "1.96 * sigma)", "0.5 * sigma)", ["tests/test_fit.py"]),
    (
        "fit factor on the whole element",
        "pipeline/inference/fit.py",
        '        for part in parameter["parts"]:',
        '        for part in ("stiffness", "damping"):',
        ["tests/test_fit.py"],
    ),
    (
        "per-pascal targets without the eardrum area",
        "pipeline/inference/targets.py",
        'values[k] = value * (area_m2 if per == "Pa" else 1.0)',
        "values[k] = value",
        ["tests/test_fit.py"],
    ),
    (
        "repair fills a cavity (its nesting ignored)",
        "pipeline/mesh/repair.py",
        "inward and len(enclosing) % 2 == 1",
        "False",
        ["tests/test_repair.py"],
    ),
    (
        "massprops takes a separate inside-out piece for a cavity",
        "pipeline/mesh/massprops.py",
        "boxes=boxes)) % 2 == 1\n        if (volume < 0) == nested:",
        "boxes=boxes)) % 2 == 0\n        if (volume < 0) == nested:",
        ["tests/test_massprops.py"],
    ),
    (
        "layers reads overlapping pieces by parity",
        "pipeline/mesh/layers.py",
        "    _require_disjoint_pieces(vertices_mm, faces)\n",
        "",
        ["tests/test_layers.py"],
    ),
    # Issue 23: a mutant on each physics kernel (the volume integrals, the model frame, the parallel-axis step,
    # eq. 4.5, the lever arms, modes, responses, the state space, MJCF, the batched evaluation).
    (
        "volume integrals without the s s' term",
        "pipeline/mesh/massprops.py",
        "+ (c * weight).T @ c + (s * weight).T @ s",
        "+ (c * weight).T @ c",
        ["tests/test_massprops.py"],
    ),
    (
        "parallel-axis step with the outer product's sign flipped",
        "pipeline/dynamics/bodies.py",
        "mass_mg * (d @ d * np.eye(3) - np.outer(d, d))",
        "mass_mg * (d @ d * np.eye(3) + np.outer(d, d))",
        ["tests/test_inertia.py"],
    ),
    (
        "model frame from landmarks left-handed",
        "pipeline/anatomy/frame.py",
        "rotation = np.stack([x, y, np.cross(x, y)])",
        "rotation = np.stack([x, y, np.cross(y, x)])",
        ["tests/test_anatomy_chain.py"],
    ),
    (
        "model frame of the stapes left-handed",
        "pipeline/anatomy/frame.py",
        "    z = np.cross(x, y)\n",
        "    z = np.cross(y, x)\n",
        ["tests/test_inertia.py", "tests/test_landmark_rules.py"],
    ),
    (
        "eq. 4.5 with the inertia ratio inverted",
        "pipeline/dynamics/parameters.py",
        "factor = frequency_ratio_squared * inertia_ratio",
        "factor = frequency_ratio_squared / inertia_ratio",
        ["tests/test_chain.py"],
    ),
    (
        "incus lever arm to the axis point, not the axis",
        "pipeline/anatomy/landmarks.py",
        "float(point_line_distance(landmarks[incus_tip], a, b))",
        "float(np.linalg.norm(landmarks[incus_tip] - a))",
        ["tests/test_landmarks.py"],
    ),
    (
        "natural frequencies in rad/s over pi",
        "pipeline/dynamics/modes.py",
        '"frequencies_hz": np.sqrt(moduli) / (2 * np.pi),',
        '"frequencies_hz": np.sqrt(moduli) / np.pi,',
        ["tests/test_analysis.py"],
    ),
    (
        "response with the damping's sign flipped",
        "pipeline/dynamics/response.py",
        "+ 1j * w * np.asarray(\n        D, dtype=np.float64\n    )",
        "- 1j * w * np.asarray(\n        D, dtype=np.float64\n    )",
        ["tests/test_analysis.py"],
    ),
    (
        "state space B without M^-1",
        "pipeline/dynamics/statespace.py",
        "np.linalg.solve(M, np.asarray(h, dtype=np.float64) / float(amplitude_n))",
        "np.asarray(h, dtype=np.float64) / float(amplitude_n)",
        ["tests/test_export.py"],
    ),
    (
        "MJCF fullinertia with two products swapped",
        "pipeline/dynamics/mjcf.py",
        "inertia[0, 1], inertia[0, 2], inertia[1, 2]]",
        "inertia[0, 2], inertia[0, 1], inertia[1, 2]]",
        ["tests/test_export.py"],
    ),
    (
        "batched point Jacobians with the lever arm's sign flipped",
        "pipeline/inference/batched.py",
        "jacobian[..., :3, :] = selection[:3] - _skew(arm) @ selection[3:]",
        "jacobian[..., :3, :] = selection[:3] + _skew(arm) @ selection[3:]",
        ["tests/test_uq.py"],
    ),
    (
        "tolerance merge of CAD corners off",
        "pipeline/mesh/formats.py",
        "    if len(topology.boundary_half_edges(faces, len(vertices))):",
        "    if False:",
        ["tests/test_meshes.py"],
    ),
    (
        "output folder guard off",
        "pipeline/core/files.py",
        "    check_output_folder(final_dir, inputs)\n",
        "",
        ["tests/test_files.py"],
    ),
    (
        "largest flat end face chooses the footplate again",
        "pipeline/anatomy/frame.py",
        "CONE_DEGREES = 30.0",
        "CONE_DEGREES = 180.0",
        ["tests/test_anatomy_chain.py"],
    ),
    (
        "non-finite JSON constants accepted",
        "pipeline/core/files.py",
        "parse_constant=_refuse_constant",
        "",
        ["tests/test_files.py"],
    ),
    (
        "Slicer's SPACE=RAS models left in RAS",
        "pipeline/mesh/vtk_files.py",
        "points = points * LPS_FROM_RAS",
        "points = points",
        ["tests/test_vtk_files.py"],
    ),
    (
        "triangle strips not alternated",
        "pipeline/mesh/vtk_files.py",
        "odd = (j % 2).astype(bool)",
        "odd = np.zeros(len(j), dtype=bool)",
        ["tests/test_vtk_files.py"],
    ),
    (
        "fused chain passes ingest",
        "pipeline/stages/ingest.py",
        "    check_chain(bones, reports, species, paths, names, chain_of, check_size)\n",
        "",
        ["tests/test_label_inputs.py"],
    ),
    (
        "float label maps not rounded",
        "pipeline/mesh/segmentation.py",
        "LABEL_ROUNDING_TOLERANCE = 1e-3",
        "LABEL_ROUNDING_TOLERANCE = 0.0",
        ["tests/test_label_inputs.py"],
    ),
    (
        "the verdict left out of stage 07",
        "pipeline/report/check_document.py",
        "    credibility.update(verdict)",
        "    0 and credibility.update(verdict)",
        ["tests/test_credibility.py"],
    ),
    (
        "a lever ratio outside its plausible range passes",
        "pipeline/report/credibility.py",
        "    if not math.isfinite(ratio) or not low <= ratio <= high:",
        "    if not math.isfinite(ratio):",
        ["tests/test_credibility.py"],
    ),
    (
        "a hold-out rated by the fit's ln residual",
        "pipeline/inference/fit.py",
        'zs = [abs(row[k]) for k in ("z_magnitude", "z_phase")',
        'zs = [abs(row[k]) for k in ("fit_residual", "z_phase")',
        ["tests/test_fit.py"],
    ),
    (
        "the rms pressure of a level used as the sine's peak",
        "pipeline/dynamics/parameters.py",
        "units.mm2_to_m2(np.sqrt(2.0) * pressure_rms_pa(spl_db) * tm_area_mm2)",
        "units.mm2_to_m2(pressure_rms_pa(spl_db) * tm_area_mm2)",
        ["tests/test_chain.py"],
    ),
    (
        "a body's inertia past its farthest landmark passes",
        "pipeline/dynamics/bodies.py",
        "GYRATION_FRACTION_MAX = 0.8",
        "GYRATION_FRACTION_MAX = 10.0",
        ["tests/test_credibility.py"],
    ),
    (
        "a specimen.toml path written into make's fragment unchecked",
        "pipeline/core/specimen_files.py",
        'validated_paths(settings, root / "specimen.toml")',
        "None",
        ["tests/test_specimen_files.py"],
    ),
    (
        "a path character make reads as code let through",
        "pipeline/core/specimen_files.py",
        'SAFE_COMPONENT = re.compile(r"[A-Za-z0-9_+-][A-Za-z0-9._+-]*")',
        'SAFE_COMPONENT = re.compile(r"[^/]+")',
        ["tests/test_specimen_files.py"],
    ),
    (
        "make deletes a stage's new manifest when killed after the swap",
        "Makefile",
        ".PRECIOUS: $(foreach st,$(STAGE_DIRS),outputs/%/$(st)/manifest.json)",
        "NOT_PRECIOUS := $(foreach st,$(STAGE_DIRS),outputs/%/$(st)/manifest.json)",
        ["tests/test_specimen_files.py"],
    ),
    (
        "a killed run's debris left for ever",
        "pipeline/core/files.py",
        "    clean_debris(final_dir)\n",
        "",
        ["tests/test_files.py"],
    ),
    (
        "a folder with any manifest.json taken for the pipeline's",
        "pipeline/core/files.py",
        "    reason = ownership_reason(final_dir)\n",
        "    reason = None\n",
        ["tests/test_files.py"],
    ),
    (
        "export mjcf writes its assets over the user's meshes",
        "pipeline/stages/export_file.py",
        "        _refuse_mesh_targets(output, meshes_mm, [*mesh_inputs, input_path, frame_path])\n",
        "",
        ["tests/test_export.py"],
    ),
    (
        "a target's spread past float arithmetic let through",
        "pipeline/inference/targets.py",
        "if not RELATIVE_SD_RANGE[0] <= sd / value <= RELATIVE_SD_RANGE[1]:",
        "if False:",
        ["tests/test_limits.py"],
    ),
    (
        "one measurement given twice counted twice",
        "pipeline/inference/targets.py",
        'if previous is not None and (value, sd, row["source"]) == previous[1:]:',
        "if False:",
        ["tests/test_limits.py"],
    ),
    (
        "Saltelli's N without an upper bound",
        "pipeline/inference/specs.py",
        "not 16 <= sobol_base <= SOBOL_BASE_MAX",
        "not 16 <= sobol_base",
        ["tests/test_limits.py"],
    ),
    (
        "a stale earlier stage read as current",
        "pipeline/core/files.py",
        '    changed = stale_input(stage_dir / "manifest.json")\n',
        "    changed = None\n",
        ["tests/test_files.py"],
    ),
    (
        "the eq. 4.5 factor on the stiffness only",
        "pipeline/inference/batched.py",
        "damping[k] = value[:, None, None] * damping[k]",
        "damping[k] = damping[k]",
        ["tests/test_uq.py"],
    ),
    (
        "the eq. 4.5 factor left out of the guinea pig's budget",
        "pipeline/inference/budget.py",
        'if model_input.get("provenance", {}).get("parameters") == "table-4.6":',
        "if False:",
        ["tests/test_uq.py"],
    ),
    (
        "a reading whose MIC reaches past its umbo sampled",
        "pipeline/inference/readings.py",
        "and not bodies.gyration_exceeds_reach(variant)",
        "",
        ["tests/test_uq.py"],
    ),
    (
        "a small sample rated by mean +- 2 SD",
        "pipeline/report/validation.py",
        'return ("pass" if abs(z) <= band_sds(row) else "fail")',
        'return ("pass" if abs(z) <= SD_BAND else "fail")',
        ["tests/test_check.py"],
    ),
    (
        "a reading the argument rejects sampled again",
        "pipeline/inference/readings.py",
        "        if option in rejected:\n            continue\n",
        "",
        ["tests/test_uq.py"],
    ),
    (
        "the squared distance returned as the distance",
        "pipeline/mesh/distance.py",
        "np.sqrt(np.asarray(squared, dtype=np.float64))",
        "np.asarray(squared, dtype=np.float64)",
        ["tests/test_distance.py"],
    ),
    (
        "the circulatory callback applies nothing",
        "pipeline/dynamics/mujoco_callback.py",
        "        data.qfrc_passive[:] -= stiffness @ data.qpos + damping @ data.qvel\n",
        "        pass\n",
        ["tests/test_export.py"],
    ),
    (
        "the circulatory callback without the antisymmetric damping",
        "pipeline/dynamics/mujoco_callback.py",
        "        data.qfrc_passive[:] -= stiffness @ data.qpos + damping @ data.qvel\n",
        "        data.qfrc_passive[:] -= stiffness @ data.qpos\n",
        ["tests/test_export.py"],
    ),
    ("MuJoCo's legacy mesh inertia", "pipeline/dynamics/mjcf.py", ' inertia="exact"/>', "/>", ["tests/test_export.py"]),
    (
        "velocity sensors in the turned site frame",
        "pipeline/dynamics/mjcf.py",
        """f'    <framelinvel name="{output}_velocity" objtype="site" objname="{site_name(marker, body)}"/>'""",
        """f'    <velocimeter name="{output}_velocity" site="{site_name(marker, body)}"/>'""",
        ["tests/test_export.py"],
    ),
    (
        "animation frames reused off by one",
        "pipeline/report/animation.py",
        "    return min(k, frames - k)\n",
        "    return min(k, frames - k - 1) if k else 0\n",
        ["tests/test_figures.py"],
    ),
]


def run_mutant(name, path, original, mutated, tests):
    """Apply one mutant, run its tests, restore; returns (killed, the failing tests' names).

    The file is restored with its bytes and its modification time, so that a
    mutant run leaves make's view of the outputs as it was (no stage re-runs).
    """
    file = REPO / path
    text = file.read_text()
    stat = file.stat()
    if original not in text:
        raise SystemExit(f"mutant {name!r}: {original!r} is not in {path} (the list is stale)")
    try:
        file.write_text(text.replace(original, mutated))
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
            cwd=REPO,
            capture_output=True,
            text=True,
        )
    finally:
        file.write_text(text)
        os.utime(file, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    failed = re.findall(r"^FAILED (\S+)", done.stdout, re.M) or re.findall(r"^ERROR (\S+)", done.stdout, re.M)
    return done.returncode != 0, failed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run the mutants whose name contains this")
    args = parser.parse_args(argv)
    survivors = []
    for name, path, original, mutated, tests in MUTANTS:
        if args.only and args.only not in name:
            continue
        killed, failed = run_mutant(name, path, original, mutated, tests)
        print(f"{'killed ' if killed else 'SURVIVED'}  {name:45s} {path:22s} {failed[0] if failed else ''}", flush=True)
        if not killed:
            survivors.append(name)
    print(f"{len(survivors)} survived" + (": " + ", ".join(survivors) if survivors else ""))
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
