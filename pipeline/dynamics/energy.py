"""Where a mode's energy sits: kinetic energy by motion, strain energy by force element.

A mode shape ``phi`` (9 complex amplitudes of the generalized coordinates)
moves the bodies; its kinetic energy is ``phi^H M phi / 2`` times w^2, and
M is block-diagonal by motion (each body's motion is taken at its centre of
gravity, :func:`pipeline.dynamics.assembly.mass_matrix`), so the kinetic
energy splits exactly into

* MIC translation (x, y, z) and MIC rotation (alpha, beta, gamma),
* stapes piston (y, along the piston axis) and stapes rocking (alpha, gamma).

The strain energy of an element is ``Re(e^H K_s e) / 2`` with ``e = G phi``
its relative motion and ``K_s`` the symmetric part of its stiffness (the
antisymmetric part stores no energy); an element whose K_s is not positive
semi-definite can show a negative share, which is reported as it is.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import assembly

if TYPE_CHECKING:
    import numpy.typing as npt

#: The coordinate groups of the kinetic energy (indices into assembly.COORDINATES).
KINETIC_GROUPS = {
    "MIC translation": (0, 1, 2),
    "MIC rotation": (3, 4, 5),
    "stapes piston": (6,),
    "stapes rocking": (7, 8),
}


def kinetic_shares(shape: npt.ArrayLike, M: npt.ArrayLike) -> dict[str, float]:
    """Fractions (summing to 1) of a mode's kinetic energy in each of :data:`KINETIC_GROUPS`.

    Parameters
    ----------
    shape : (9,) complex
        The mode shape (any scaling).
    M : (9, 9) float
        Mass matrix, SI.

    Returns
    -------
    dict
        Group name -> fraction.
    """
    phi = np.asarray(shape, dtype=np.complex128)
    mass = np.asarray(M, dtype=np.float64)
    energies = {
        name: float(np.real(np.conj(phi[list(g)]) @ mass[np.ix_(g, g)] @ phi[list(g)]))
        for name, g in KINETIC_GROUPS.items()
    }
    total = sum(energies.values())
    return {name: value / total for name, value in energies.items()}


def strain_shares(shape: npt.ArrayLike, model_input: dict) -> dict[str, float]:
    """Fractions of a mode's strain energy in each force element.

    Parameters
    ----------
    shape : (9,) complex
    model_input : dict
        The model input (``bodies``, ``markers``, ``elements``), SI.

    Returns
    -------
    dict
        Element name -> fraction of the summed strain energy (negative where
        the element's symmetric stiffness is not positive semi-definite).
    """
    phi = np.asarray(shape, dtype=np.complex128)
    bodies = {
        name: {"center_of_mass": np.asarray(body["center_of_mass"], dtype=np.float64)}
        for name, body in model_input["bodies"].items()
    }
    markers = {name: np.asarray(point, dtype=np.float64) for name, point in model_input["markers"].items()}
    energies = {}
    for element in model_input["elements"]:
        jacobian = assembly.element_jacobian(element, bodies, markers)
        stiffness = assembly.element_matrix(element["stiffness"], f"element {element['name']!r} stiffness")
        relative = jacobian @ phi
        energies[element["name"]] = float(np.real(np.conj(relative) @ (0.5 * (stiffness + stiffness.T)) @ relative))
    total = sum(energies.values())
    return {name: value / total for name, value in energies.items()}


def energy_description(shape: npt.ArrayLike, M: npt.ArrayLike, model_input: dict) -> dict:
    """Kinetic shares, strain shares and a one-line text of a mode.

    Returns
    -------
    dict
        ``kinetic`` and ``strain`` (:func:`kinetic_shares`,
        :func:`strain_shares`), ``largest_strain`` (element name) and
        ``text``, e.g. "kinetic energy: MIC translation 8 %, rotation 90 %;
        stapes piston 1 %, rocking 1 %; most strain energy: lig_mallei_anterius
        (62 %)".
    """
    kinetic = kinetic_shares(shape, M)
    strain = strain_shares(shape, model_input)
    largest = max(strain, key=strain.get)
    percent = {name: 100 * value for name, value in kinetic.items()}
    text = (
        f"kinetic energy: MIC translation {percent['MIC translation']:.0f} %, rotation "
        f"{percent['MIC rotation']:.0f} %; stapes piston {percent['stapes piston']:.0f} %, rocking "
        f"{percent['stapes rocking']:.0f} %; most strain energy: {largest} ({100 * strain[largest]:.0f} %)"
    )
    return {"kinetic": kinetic, "strain": strain, "largest_strain": largest, "text": text}
