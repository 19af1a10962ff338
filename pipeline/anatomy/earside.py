"""Ear side: which ear a specimen is, and the mirror that carries parameters from one ear to the other.

The model frame (docs/design.md, "Frames and senses") is anatomical on two
axes and follows from them on the third:

* x, the footplate's long axis, points anterior (towards the lig. mallei
  anterius KH5);
* y, the piston direction, points medial (from the stapes head into the
  vestibule);
* z = x cross y, so z points **superior in a right ear** and **inferior in a
  left ear**.

A left ear is the mirror image of a right ear. In model coordinates the mirror
that maps one onto the other keeps anterior and medial and reverses z, the
reflection ``S = diag(1, 1, -1)``. Under a reflection a displacement u goes to
``S u`` but a rotation vector (a pseudo-vector) goes to ``det(S) S theta =
diag(-1, -1, 1) theta``. So the 6-vector of an element's relative motion
``[dr; dphi]`` (order x, y, z, alpha, beta, gamma) maps by

    T = diag(1, 1, -1, -1, -1, 1),

and an element matrix measured on one ear is ``T K T`` on the other (T is its
own inverse and transpose): the entries that couple an odd number of z, alpha,
beta components change sign, the diagonal and the couplings among x, y,
gamma do not.

Which ear the seed's tables describe (:data:`SEED_EAR`)
------------------------------------------------------
The seed does not say. We read it from the tympanic membrane's 6x6 of Table
4.6: the softest direction of its translational block is (-0.038, 0.995,
0.094), i.e. the membrane yields most along y tilted 2.2 degrees towards -x
and 5.4 degrees towards +z, as a membrane yields most along its normal. The
medial normal of a real human eardrum leans posterior and superior (the
membrane faces lateral, anterior and inferior): measured here on the
OpenEar ALPHA eardrum (``Tympanic_Membrane.glb``) in the model frame of that
specimen, its medial normal leans 13 degrees posterior and 4 degrees superior.
Posterior is -x in the model frame; superior is +z only in a right ear. Of the
four combinations of side and sense of x, only a right ear with x anterior
puts both leanings of the seed's matrix where a real eardrum's are, so the
tables are taken as a right ear's. The evidence is one matrix and a few
degrees of lean; :data:`SEED_EAR` is therefore a named choice
(``[model] parameters_ear`` in specimen.toml), not a hidden constant.

Deciding a specimen's side (:func:`side_from_landmarks`)
------------------------------------------------------
From the handedness of three anatomical directions taken from the landmarks
in the mesh's own (right-handed) coordinates: anterior ``a`` from the
posterior incudal ligament KA1 to the anterior mallear ligament KH5, medial
``m`` from the umbo KH7 to the footplate centre KAR, superior ``s`` from the
umbo KH7 to the middle of the hinge KH5-KA1 (the umbo is the lowest point of
the malleus). ``det[a, m, s] > 0`` is a right ear, ``< 0`` a left one; the
three directions are made orthogonal first, and how far from a clean frame
they were is reported beside the answer.
"""

import numpy as np


SIDES = ("left", "right")

#: The ear the seed's parameter tables describe (see the module docstring).
SEED_EAR = "right"

#: The reflection between a left and a right ear in model coordinates (x anterior, y medial).
MIRROR_3 = np.diag([1.0, 1.0, -1.0])

#: The same reflection on an element's 6-vector [dr; dphi]: rotations are pseudo-vectors.
MIRROR_6 = np.diag([1.0, 1.0, -1.0, -1.0, -1.0, 1.0])

#: Below this |det| of the three unit directions (an orthonormal frame gives 1)
#: the landmarks hardly span a frame and the decision is called unsure.
UNSURE_DETERMINANT = 0.3


def mirror_element_matrix(matrix):
    """An element's 6x6 stiffness or damping (or a 6-vector diagonal) on the other ear: ``T K T``.

    Parameters
    ----------
    matrix : (6,) or (6, 6) array_like
        Order x, y, z, alpha, beta, gamma; SI.

    Returns
    -------
    ndarray
        The same shape: a 6-vector (a diagonal) is unchanged, since T K T
        keeps the diagonal.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape == (6,):
        return matrix.copy()
    return MIRROR_6 @ matrix @ MIRROR_6


def mirror_point(point):
    """A point (..., 3) in model coordinates on the other ear: z reversed."""
    return np.asarray(point, dtype=np.float64) @ MIRROR_3


def mirror_tensor(tensor):
    """A 3x3 inertia tensor in model axes on the other ear: ``S I S``."""
    return MIRROR_3 @ np.asarray(tensor, dtype=np.float64) @ MIRROR_3


def needs_mirror(specimen_side, parameters_side=SEED_EAR):
    """True when the parameter set was measured on the other ear than the specimen's."""
    for side in (specimen_side, parameters_side):
        if side not in SIDES:
            raise ValueError(f"ear side must be one of {SIDES}, got {side!r}")
    return specimen_side != parameters_side


def side_from_landmarks(points_mm):
    """The ear side of a specimen from its landmarks, and how it was decided.

    Parameters
    ----------
    points_mm : dict
        Label -> (3,) position in any right-handed coordinates (the meshes',
        mm), with KH5, KA1, KH7 and KAR.

    Returns
    -------
    dict
        ``side`` ("left" or "right"), ``determinant`` (det of the unit
        directions [anterior, medial, superior] before they are made
        orthogonal; +-1 for a clean frame), ``unsure`` (bool: |det| below
        :data:`UNSURE_DETERMINANT`), ``how`` (one line), and the three unit
        directions ``anterior``, ``medial``, ``superior``.
    """
    need = ("KH5", "KA1", "KH7", "KAR")
    missing = [label for label in need if label not in points_mm]
    if missing:
        raise ValueError(f"ear side: landmarks {', '.join(missing)} are needed to tell the side")
    p = {label: np.asarray(points_mm[label], dtype=np.float64) for label in need}
    directions = {
        "anterior": p["KH5"] - p["KA1"],
        "medial": p["KAR"] - p["KH7"],
        "superior": 0.5 * (p["KH5"] + p["KA1"]) - p["KH7"],
    }
    units = {}
    for name, vector in directions.items():
        length = np.linalg.norm(vector)
        if not length > 0:
            raise ValueError(f"ear side: the landmarks give no {name} direction (two points coincide)")
        units[name] = vector / length
    determinant = float(np.linalg.det(np.stack([units["anterior"], units["medial"], units["superior"]])))
    side = "right" if determinant > 0 else "left"
    unsure = abs(determinant) < UNSURE_DETERMINANT
    how = (
        f"det[anterior KA1->KH5, medial KH7->KAR, superior KH7->hinge] = {determinant:+.2f} "
        f"in the meshes' coordinates: {side} ear" + (" (unsure: the directions hardly span a frame)" if unsure else "")
    )
    return {
        "side": side,
        "determinant": determinant,
        "unsure": unsure,
        "how": how,
        **{name: vector.tolist() for name, vector in units.items()},
    }
