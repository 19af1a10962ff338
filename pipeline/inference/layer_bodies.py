"""Two-density bodies over a stack of samples: the model's bodies from the layer splits at any densities and f.

Mass, first and second moments of a bone are linear in the two densities
once shell and core are split: ``rho_c (bone - core) + rho_t core``
(:mod:`pipeline.stages.layers`). The core depends on the thickness fraction f; its
volume integrals are precomputed at a few fractions (``layer_splits.json``:
:data:`pipeline.mesh.layer_splits.SPLIT_FRACTIONS` and the specimen's own, recorded by
stage 05 and completed by the uq stage) and interpolated quadratically in f
through f = 0, where the core is the whole bone, and the splits
(:func:`_interpolate`). The error of that interpolation is measured
(:func:`thickness_interpolation_error`) against a split at
:data:`pipeline.mesh.layer_splits.SPLIT_CHECK_FRACTION` that is never a node.
"""

import math

import numpy as np

from ..core import rigidbody, units
from ..dynamics import assembly
from ..dynamics.modes import batched_undamped_frequencies
from ..mesh import massprops


def split_fractions(splits):
    """The thickness fractions of the interpolation's nodes, ascending: 0 (the core is the bone) and the splits."""
    fractions = None
    for bone in splits["bones"].values():
        own = sorted(c["thickness_fraction"] for c in bone["cores"])
        fractions = own if fractions is None else sorted(set(fractions) & set(own))
    return [0.0] + [f for f in fractions if f > 0]


def _split_arrays(splits):
    """Node fractions (n,) and per bone its body, bone integrals and core integrals at the nodes, mm."""
    fractions = split_fractions(splits)
    bones = {}
    for name, entry in splits["bones"].items():
        whole = entry["bone"]
        by_f = {c["thickness_fraction"]: c for c in entry["cores"]}
        cores = [whole if f == 0 else by_f[f] for f in fractions]
        bones[name] = {
            "body": splits["body_of_bone"][name],
            "bone": (
                float(whole["volume_mm3"]),
                np.asarray(whole["first_mm4"], dtype=float),
                np.asarray(whole["second_mm5"], dtype=float),
            ),
            "cores": (
                np.array([c["volume_mm3"] for c in cores], dtype=float),
                np.array([c["first_mm4"] for c in cores], dtype=float),
                np.array([c["second_mm5"] for c in cores], dtype=float),
            ),
        }
    return np.asarray(fractions, dtype=float), bones


def _interpolate(fractions, values, f):
    """Quadratic (Lagrange) interpolation through the three nodes nearest each f: (S, ...) from nodes (n, ...).

    The stencil of f in [f_k, f_k+1] is nodes k-1, k, k+1 (k, k+1, k+2 at the
    first interval), so a node's value is returned exactly; with two nodes the
    interpolation is linear.
    """
    f = np.clip(np.atleast_1d(np.asarray(f, dtype=float)), fractions[0], fractions[-1])
    n = len(fractions)
    if n == 2:
        w = (f - fractions[0]) / (fractions[1] - fractions[0])
        shape = (-1,) + (1,) * (values.ndim - 1)
        return values[0] * (1 - w).reshape(shape) + values[1] * w.reshape(shape)
    interval = np.clip(np.searchsorted(fractions, f, side="right") - 1, 0, n - 2)
    first = np.clip(interval - 1, 0, n - 3)
    result = 0.0
    for j in range(3):
        node = first + j
        weight = np.ones_like(f)
        for m in range(3):
            if m != j:
                other = first + m
                weight = weight * (f - fractions[other]) / (fractions[node] - fractions[other])
        shape = (-1,) + (1,) * (values.ndim - 1)
        result = result + values[node] * weight.reshape(shape)
    return result


def bodies_from_splits(splits, rho_c, rho_t, fraction, cores=None):
    """The model's two bodies (SI) of a batch of densities and thickness fractions.

    Parameters
    ----------
    splits : dict
        ``layer_splits.json`` of stage 05 (volume integrals about the model
        origin in model axes, mm).
    rho_c, rho_t : (S,) array_like
        Cortical and trabecular densities, mg/mm^3.
    fraction : (S,) array_like
        Thickness fraction f of eq. 4.2; the core's integrals are
        interpolated (:func:`_interpolate`) between f = 0 and the splits.
    cores : dict, optional
        Bone -> core integrals (``volume_mm3``, ``first_mm4``,
        ``second_mm5``) to use instead of the interpolation (the check split).

    Returns
    -------
    mass : (S, 2) float
        kg, bodies in the order of :data:`pipeline.dynamics.assembly.BODIES`.
    center : (S, 2, 3) float
        Centres of gravity, m, model frame.
    inertia : (S, 2, 3, 3) float
        About the centre of gravity, kg*m^2, model axes.
    """
    rho_c, rho_t, fraction = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (rho_c, rho_t, fraction))
    fractions, bones = _split_arrays(splits)
    S = len(fraction)
    totals = {body: [np.zeros(S), np.zeros((S, 3)), np.zeros((S, 3, 3))] for body in assembly.BODIES}
    for name, entry in bones.items():
        if cores is None:
            core = [_interpolate(fractions, c, fraction) for c in entry["cores"]]
        else:
            given = cores[name]
            core = [
                np.full(S, float(given["volume_mm3"])),
                np.tile(np.asarray(given["first_mm4"], dtype=float), (S, 1)),
                np.tile(np.asarray(given["second_mm5"], dtype=float), (S, 1, 1)),
            ]
        for k, (whole, part) in enumerate(zip(entry["bone"], core)):
            shape = (-1,) + (1,) * (part.ndim - 1)
            (body_part,) = massprops.two_density_integrals(
                (whole,), (part,), rho_c.reshape(shape), rho_t.reshape(shape)
            )
            totals[entry["body"]][k] = totals[entry["body"]][k] + body_part
    mass = np.stack([totals[b][0] for b in assembly.BODIES], axis=1)
    first = np.stack([totals[b][1] for b in assembly.BODIES], axis=1)
    second = np.stack([totals[b][2] for b in assembly.BODIES], axis=1)
    center = first / mass[..., None]
    central = second - mass[..., None, None] * center[..., :, None] * center[..., None, :]
    inertia = rigidbody.inertia_from_second_moment(central)
    # mg -> kg, mm -> m, mg*mm^2 -> kg*m^2.
    return units.mg_to_kg(mass), units.mm_to_m(center), units.mg_mm2_to_kg_m2(inertia)


def thickness_interpolation_error(splits, evaluator=None):
    """The interpolation in f, measured at the check split (never an interpolation node).

    Returns
    -------
    dict
        ``nodes`` (fractions), ``check_fraction``, ``densities_mg_mm3``,
        ``per_body``: the relative difference of mass, of the centre (its
        shift over the body's radius of gyration) and the largest of the
        principal moments, interpolated against the check split's body; with
        an evaluator also ``frequencies``: f1-f3 of the model with either
        body (the specimen's densities, everything else as given).
    """
    check = splits["check"]
    fraction = next(iter(check.values()))["thickness_fraction"]
    rho_c, rho_t = splits["layers"]["cortical_density_mg_mm3"], splits["layers"]["trabecular_density_mg_mm3"]
    scheme = bodies_from_splits(splits, [rho_c], [rho_t], [fraction])
    exact = bodies_from_splits(splits, [rho_c], [rho_t], [fraction], cores=check)
    per_body = {}
    for b, body in enumerate(assembly.BODIES):
        gyration = math.sqrt(np.trace(exact[2][0, b]) / exact[0][0, b])
        moments = np.linalg.eigvalsh(exact[2][0, b])
        per_body[body] = {
            "mass": float(scheme[0][0, b] / exact[0][0, b] - 1),
            "center_over_gyration_radius": float(np.linalg.norm(scheme[1][0, b] - exact[1][0, b]) / gyration),
            "principal_moments": float(np.max(np.abs(np.linalg.eigvalsh(scheme[2][0, b]) / moments - 1))),
        }
    result = {
        "nodes": split_fractions(splits),
        "check_fraction": fraction,
        "check_grid": next(iter(check.values()))["grid"],
        "densities_mg_mm3": [rho_c, rho_t],
        "per_body": per_body,
        "largest": max(max(abs(v) for v in entry.values()) for entry in per_body.values()),
    }
    if evaluator is not None:
        freqs = []
        for bodies in (scheme, exact):
            sampled = evaluator.base_sampled(1)
            sampled.update(mass=bodies[0], center=bodies[1], inertia=bodies[2])
            M, _, K, _ = evaluator.matrices(sampled)
            freqs.append(batched_undamped_frequencies(M, K)[0][0, :3])
        result["frequencies"] = {
            "interpolated_hz": freqs[0].tolist(),
            "check_split_hz": freqs[1].tolist(),
            "largest_relative": float(np.max(np.abs(freqs[0] / freqs[1] - 1))),
        }
    return result
