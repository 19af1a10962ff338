"""Is the chain whole, and does one bone's file or segment hold several bones?

The model needs a stapes (its frame is the stapes') and the malleus and the
incus, or the two as one ``mic`` (:func:`missing_bones`). Stage 05 refuses a
chain without them, and stage 01 refuses it too, with the same words, so
that a specimen does not pass four stages first.

The usual reason a bone is missing from a segmentation is that the whole
chain is one segment: the joints of a clinical CT are a voxel or two wide and
thresholding fuses them. Such a segment, taken as one bone, is far larger
than that bone (:func:`fused_evidence`): its volume exceeds the species'
mean volume of the bone by more than :data:`FUSED_SD` standard deviations
*and* is more than :data:`FUSED_FACTOR` times the mean (for ``mic`` the
malleus' and incus' sums; the openear-alpha stapes, 2.3 mm^3 against
1.24 +- 0.29 mm^3, is +3.7 SD and 1.9 times the mean: a real bone may well
be that large), or, for a species without volumes, its length exceeds
:data:`FUSED_FACTOR` times its reference length. The remedy is the same
whatever the cause (:func:`fused_message`): split the segment in 3D Slicer's
Segment Editor, with "Islands" where the bones are separate pieces, with
"Scissors" where they touch.

Stage 01 uses the evidence only where the file is refused anyway (an
incomplete chain, or a bone longer than its species' plausible range), to
say what is wrong; it never refuses a chain that would pass without it. A
length beyond :data:`pipeline.core.units.BONE_EXTENT_LIMITS_MM`, or a chain
whose other bones do not fit the stated units either, is a unit error, not
a fusion, and is left to the unit check.
"""

import numpy as np

from ..core import species as species_tables
from ..core.errors import InputError
from ..core.units import BONE_EXTENT_LIMITS_MM, PLAUSIBLE_FACTOR, check_chain_units, mm_per_unit, reference_length
from ..mesh import segmentation
from .landmarks import bone_length_mm

#: A bone beyond its species' mean by this many SD (and :data:`FUSED_FACTOR` times the mean) holds more.
FUSED_SD = 4.0
#: ... and beyond this many times the mean (volume; or the reference length where no volume is known).
FUSED_FACTOR = 2.0
#: What the user does about a fused segment.
REMEDY = segmentation.REMEDY


def missing_bones(bones):
    """The one-line reason a chain cannot make the model, or None.

    Parameters
    ----------
    bones : iterable of str
        The bones the specimen has (``malleus``, ``incus``, ``mic``, ``stapes``).

    Returns
    -------
    str or None
        ``"no stapes mesh: the model frame is taken from the stapes"`` or
        ``"the MIC needs malleus and incus meshes, or mic"``; None when the
        chain is whole.
    """
    names = set(bones)
    if "stapes" not in names:
        return "no stapes mesh: the model frame is taken from the stapes"
    if "mic" not in names and not {"malleus", "incus"} <= names:
        return "the MIC needs malleus and incus meshes, or mic"
    return None


def volume_range(bone, species):
    """(mean, sd, source) of a bone's volume in mm^3 for its species, or None.

    From the species' ``volume_mm3`` rows (:mod:`pipeline.core.species`); a
    fused ``mic`` is the malleus' and the incus' together (means added, SDs
    in quadrature).
    """
    rows = {
        row.get("bone"): row
        for row in species_tables.validation_rows(species)
        if row["quantity"] == "volume_mm3" and "sd" in row
    }
    parts = ("malleus", "incus") if bone == "mic" else (bone,)
    if not all(part in rows for part in parts):
        return None
    mean = sum(float(rows[part]["mean"]) for part in parts)
    sd = float(np.sqrt(sum(float(rows[part]["sd"]) ** 2 for part in parts)))
    return mean, sd, species_tables.short_citation(rows[parts[0]]["source"])


def fused_evidence(bone, volume_mm3, length_mm, species):
    """Why a bone looks like several bones, or None.

    Parameters
    ----------
    bone : str
    volume_mm3 : float
        The bone's enclosed volume (its sign is ignored).
    length_mm : float
        Its length (largest distance between two of its points).
    species : str

    Returns
    -------
    str or None
        For example ``"a human malleus is 13.85 +- 2.15 mm^3 (Ivanovic et al.
        2024)"``; None when the bone is within :data:`FUSED_SD` SD or
        :data:`FUSED_FACTOR` times its mean, when the species has neither
        volume nor length for it, or when ``length_mm`` is beyond any
        ossicle (a unit error).
    """
    if not length_mm <= BONE_EXTENT_LIMITS_MM[1]:
        return None
    volume = volume_range(bone, species)
    if volume is not None:
        mean, sd, source = volume
        if abs(volume_mm3) > max(mean + FUSED_SD * sd, FUSED_FACTOR * mean):
            return f"a {species} {bone} is {mean:.3g} +- {sd:.2g} mm^3 ({source})"
        return None
    reference = reference_length(bone, species)
    if reference is not None and length_mm > FUSED_FACTOR * reference[0]:
        return f"a {species} {bone} is about {reference[0]:.3g} mm long ({reference[1]})"
    return None


def longer_than_plausible(bone, length_mm, species):
    """True when a bone is longer than the unit check accepts (twice its species' reference length)."""
    reference = reference_length(bone, species)
    return reference is not None and length_mm > PLAUSIBLE_FACTOR * reference[0]


def shorter_than_plausible(bone, length_mm, species):
    """True when a bone is shorter than the unit check accepts (half its species' reference length)."""
    reference = reference_length(bone, species)
    return reference is not None and length_mm < reference[0] / PLAUSIBLE_FACTOR


def fused_message(where, volume_mm3, length_mm, pieces, evidence):
    """The one line for a fused segment or file.

    Parameters
    ----------
    where : str
        ``"segment 'Bones' of Segmentation.seg.nrrd"``, ``"malleus.vtk"`` ...
    volume_mm3, length_mm : float
    pieces : int
        Its connected pieces (islands).
    evidence : str
        From :func:`fused_evidence`.
    """
    return (
        f"{where} looks like several bones fused ({abs(volume_mm3):.3g} mm^3, {length_mm:.3g} mm long, "
        f"{pieces} {'piece' if pieces == 1 else 'pieces'}; {evidence}): {REMEDY}"
    )


def check_sizes(bones, units, species_name, paths):
    """The species-aware size check of a chain (see the module docstring); bones: name -> (vertices_mm, faces)."""
    factor = mm_per_unit(units)
    lengths = {bone: bone_length_mm(vertices_mm) / factor for bone, (vertices_mm, _) in bones.items()}
    check_chain_units(lengths, units, species_name, paths)
    return {bone: length * factor for bone, length in lengths.items()}


def check_chain(bones, reports, species_name, paths, names=None, chain_of=None, check_size=True):
    """Refuse a bone that holds several bones, or (``chain_of`` given) a chain the model cannot be made of.

    The kernels are this module's, which stage 05 applies too. A bone with the evidence of :func:`pipeline.anatomy.fused_evidence`
    is refused with the remedy (split it in 3D Slicer) where the file would
    be refused anyway: the chain is incomplete, or the bone is longer than
    its species' plausible range (the unit check's). An incomplete chain
    without such a bone gets stage 05's words, and the remedy as the likely
    cause where it came from a segmentation.

    Parameters
    ----------
    bones : dict
        Bone -> (vertices_mm, faces).
    reports : dict
        Bone -> its :func:`pipeline.mesh.description.mesh_report` (volume, connected components).
    species_name : str or None
    paths : dict
        Bone -> its file or source.
    names : dict, optional
        Bone -> how a message names its source; default ``paths``.
    chain_of : path, optional
        The specimen's ``specimen.toml``: the chain must be whole.
    check_size : bool
        False (``--no-size-check``): no fused check, only the chain's.
    """
    missing = missing_bones(bones) if chain_of is not None else None
    species_name = species_name or "human"
    if check_size:
        lengths = {bone: bone_length_mm(vertices_mm) for bone, (vertices_mm, _) in bones.items()}
        for bone, length in lengths.items():
            evidence = fused_evidence(bone, reports[bone]["signed_volume_mm3"], length, species_name)
            # Where the other bones do not fit the stated units either, the units are wrong: the unit check says so.
            others_fit = all(
                not longer_than_plausible(other, other_length, species_name)
                and not shorter_than_plausible(other, other_length, species_name)
                for other, other_length in lengths.items()
                if other != bone
            )
            if evidence and others_fit and (missing or longer_than_plausible(bone, length, species_name)):
                where = (names or {}).get(bone) or f"the {bone} mesh"
                raise InputError(
                    paths.get(bone) if names is None else None,
                    fused_message(
                        where,
                        reports[bone]["signed_volume_mm3"],
                        length,
                        reports[bone]["connected_components"],
                        evidence,
                    ),
                )
    if missing:
        have = ", ".join(bones) or "no bone"
        cause = (
            f"; if it is inside another segment, {REMEDY}"
            if names
            else "; name its file <bone>.<suffix> (e.g. stapes.stl) or in [bones] of specimen.toml"
        )
        raise InputError(chain_of, f"{missing} (the specimen has {have}){cause}")
