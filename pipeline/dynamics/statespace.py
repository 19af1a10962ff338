"""The state space of the chain for MATLAB and python-control: ``chain.mat`` and ``chain.npz`` (stage 08).

:func:`state_space`: ``x' = A x + B u``, ``y = C x + D u`` with ``x = [q; q']``,
u the excitation force (N) and the sound pressure (Pa, through the membrane
area), y the umbo and footplate displacements and velocities along y, the
stapes volume velocity and rocking angles; :func:`element_arrays` the force
elements (K_e, C_e, G, points, the sign convention); :func:`statespace_arrays`
puts them, M, K, h and the damping matrix (``D_damping``: ``D`` is the feedthrough of ``ss(A, B, C, D)``), names
and units beside it. :func:`mat_bytes` and :func:`npz_bytes` write them with a
fixed MAT header and fixed zip dates, so the same model gives the same bytes.
The file wrapper is :mod:`pipeline.stages.export`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import io
import json
import zipfile

import numpy as np

from . import mjcf, assembly
from .modes import state_matrix
from .response import output_rows
from ..core import units
from .assembly import COORDINATES

if TYPE_CHECKING:
    import numpy.typing as npt

#: The npz's zip comment: how ``export -o`` knows a chain.npz is one it may replace (core/files.py).
NPZ_MARK = b"written by middle-ear-pipeline"
#: Description in the 116-byte header of a MAT-file (scipy writes the date there).
MAT_HEADER = "MATLAB 5.0 MAT-file, written by middle-ear-pipeline stage 08_export (pipeline/stages/export.py)"

#: Date of every entry of the .npz zip (the zip format's earliest).
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


#: The stapes's rocking coordinates (rad): rotations about the two axes across the piston direction y.
ROCKING = ("alpha_stapes", "gamma_stapes")

#: Sign convention of the element arrays (docs/exports.md): what ``element_K``, ``element_C``, ``element_G`` mean.
ELEMENT_CONVENTION = (
    "e = [dr; dphi] = G q is the motion of body_b relative to body_a at the element's point (G = J_b(P) - J_a(P), "
    "ground J = 0; rows x, y, z in m, alpha, beta, gamma in rad); the element pulls body_b back with "
    "-(K_e e + C_e e') (force at P, torque; components in the model frame) and pushes body_a with the opposite; "
    "K = sum G' K_e G, D_damping = sum G' C_e G"
)


def state_space(
    M: npt.ArrayLike,
    D: npt.ArrayLike,
    K: npt.ArrayLike,
    h: npt.ArrayLike,
    amplitude_n: float,
    output_rows: dict,
    tm_area_m2: float | None = None,
    footplate_area_m2: float | None = None,
) -> dict:
    """``x' = A x + B u``, ``y = C x + D u`` of the model, ``x = [q; q']``.

    Parameters
    ----------
    M, D, K : (9, 9) array_like
        SI.
    h : (9,) array_like
        Right-hand side including the amplitude (N, N*m).
    amplitude_n : float
        The force amplitude in h, N.
    output_rows : dict
        Name -> (9,) row c of a displacement ``c . q`` (m):
        :func:`pipeline.dynamics.response.output_rows`.
    tm_area_m2 : float, optional
        Effective tympanic-membrane area: with it, a second input, the sound
        pressure (Pa), whose force is pressure times area.
    footplate_area_m2 : float, optional
        With it (and a ``footplate`` output), the output ``stapes_volume_velocity``
        (m^3/s): area times the footplate's piston velocity.

    Returns
    -------
    dict
        ``A`` (18, 18); ``B`` (18, n_in): per newton ``[0; M^-1 h / a]``, then
        per pascal (that times the area); ``C`` (n_out, 18): each output's
        displacement (m), then each one's velocity (m/s), then the volume
        velocity (m^3/s), then the rocking angles :data:`ROCKING` (rad);
        ``D`` (n_out, n_in) zeros; ``input_names``, ``input_units``,
        ``output_names``, ``output_units``.
    """
    M = np.asarray(M, dtype=np.float64)
    n = M.shape[0]
    A = state_matrix(M, D, K)
    per_newton = np.concatenate([np.zeros(n), np.linalg.solve(M, np.asarray(h, dtype=np.float64) / float(amplitude_n))])
    columns, input_names, input_units = [per_newton], ["excitation_force"], ["N"]
    if tm_area_m2 is not None:
        columns.append(per_newton * float(tm_area_m2))
        input_names.append("sound_pressure")
        input_units.append("Pa")
    names, rows = list(output_rows), [np.asarray(r, dtype=np.float64) for r in output_rows.values()]
    zero = np.zeros(n)
    C = [np.concatenate([r, zero]) for r in rows] + [np.concatenate([zero, r]) for r in rows]
    output_names = [f"{name}_displacement" for name in names] + [f"{name}_velocity" for name in names]
    output_units = ["m"] * len(names) + ["m/s"] * len(names)
    if footplate_area_m2 is not None and "footplate" in output_rows:
        C.append(np.concatenate([zero, float(footplate_area_m2) * np.asarray(output_rows["footplate"], dtype=float)]))
        output_names.append("stapes_volume_velocity")
        output_units.append("m^3/s")
    for coordinate in ROCKING:
        C.append(np.concatenate([np.eye(n)[COORDINATES.index(coordinate)], zero]))
        output_names.append(f"stapes_rocking_{coordinate.split('_')[0]}")
        output_units.append("rad")
    C = np.array(C)
    B = np.array(columns).T
    return {
        "A": A,
        "B": B,
        "C": C,
        "D": np.zeros((C.shape[0], B.shape[1])),
        "input_names": input_names,
        "input_units": input_units,
        "output_names": output_names,
        "output_units": output_units,
    }


def element_arrays(model_input: dict) -> dict:
    """The force elements as arrays: names, bodies, markers, points (m), K_e, C_e (6x6) and G (6x9).

    Returns
    -------
    dict
        ``element_names``, ``element_body_a``, ``element_body_b``, ``element_marker`` (lists of str),
        ``element_point_m`` (n, 3), ``element_K`` and ``element_C`` (n, 6, 6; units by block, N/m,
        N/rad, N, N*m/rad and their *s), ``element_G`` (n, 6, 9), ``element_convention`` (str,
        :data:`ELEMENT_CONVENTION`).
    """
    elements = model_input["elements"]
    return {
        "element_names": [e["name"] for e in elements],
        "element_body_a": [e["body_a"] for e in elements],
        "element_body_b": [e["body_b"] for e in elements],
        "element_marker": [e["marker"] for e in elements],
        "element_point_m": np.array([model_input["markers"][e["marker"]] for e in elements], dtype=float).reshape(
            -1, 3
        ),
        "element_K": np.array([assembly.element_matrix(e["stiffness"], e["name"]) for e in elements]).reshape(-1, 6, 6),
        "element_C": np.array([assembly.element_matrix(e["damping"], e["name"]) for e in elements]).reshape(-1, 6, 6),
        "element_G": np.array(
            [assembly.element_jacobian(e, model_input["bodies"], model_input["markers"]) for e in elements]
        ).reshape(-1, 6, assembly.N_COORDINATES),
        "element_convention": ELEMENT_CONVENTION,
    }


def statespace_arrays(model_input: dict, assembled: dict) -> dict:
    """Everything ``chain.mat`` and ``chain.npz`` hold: arrays, names, units (see docs/exports.md)."""
    M, D, K, h = (np.asarray(assembled[k], dtype=float) for k in ("M", "D", "K", "h"))
    excitation = assembled["excitation"]
    amplitude = float(excitation["amplitude_N"])
    rows = output_rows(model_input, mjcf.OUTPUTS)
    acoustics = model_input.get("acoustics") or {}
    tm_area, footplate_area = acoustics.get("tm_area_effective_mm2"), acoustics.get("footplate_area_mm2")
    system = state_space(
        M,
        D,
        K,
        h,
        amplitude,
        rows,
        None if tm_area is None else units.mm2_to_m2(float(tm_area)),
        None if footplate_area is None else units.mm2_to_m2(float(footplate_area)),
    )
    coordinates = list(assembly.COORDINATES)
    coordinate_units = list(assembly.COORDINATE_UNITS)
    unit_text = {
        "A": "1/s and 1/s^2 by block, x = [q; q']",
        "B": "per unit of each input (N, Pa)",
        "C": "per unit of x: m (displacements), m/s (velocities), m^3/s (volume velocity), rad (rocking)",
        "M": assembled["units"]["M"],
        "D_damping": assembled["units"]["D"],
        "K": assembled["units"]["K"],
        "h": assembled["units"]["h"],
        "states": dict(
            zip(
                coordinates + [f"{c}_rate" for c in coordinates],
                coordinate_units + [f"{u}/s" for u in coordinate_units],
            )
        ),
        "inputs": dict(zip(system["input_names"], system["input_units"])),
        "outputs": dict(zip(system["output_names"], system["output_units"])),
        "element_K": "N/m, N/rad (rows x-z, columns alpha-gamma), N, N*m/rad by 3x3 block",
        "element_C": "the same per s",
        "element_G": "m (rows x-z) and rad (alpha-gamma) per unit of q",
    }
    return {
        "A": system["A"],
        "B": system["B"],
        "C": system["C"],
        "D": system["D"],
        "M": M,
        "D_damping": D,
        "K": K,
        "h": h,
        "coordinate_names": coordinates,
        "coordinate_units": coordinate_units,
        "state_names": coordinates + [f"{c}_rate" for c in coordinates],
        "state_units": coordinate_units + [f"{u}/s" for u in coordinate_units],
        "input_names": system["input_names"],
        "input_units": system["input_units"],
        "output_names": system["output_names"],
        "output_units": system["output_units"],
        "excitation_amplitude_N": amplitude,
        "excitation_frequency_Hz": float(excitation["frequency_Hz"]),
        "excitation_direction": np.asarray(excitation["direction"], dtype=float),
        "excitation_marker": excitation["marker"],
        "tm_area_m2": float("nan") if tm_area is None else units.mm2_to_m2(float(tm_area)),
        "footplate_area_m2": float("nan") if footplate_area is None else units.mm2_to_m2(float(footplate_area)),
        **element_arrays(model_input),
        "units_json": json.dumps(unit_text, sort_keys=True),
        "equation": "M q'' + D_damping q' + K q = h sin(2 pi f t); x' = A x + B u, y = C x + D u, x = [q; q'], "
        "u = [excitation force (N): h / amplitude per newton; sound pressure (Pa, where the "
        "tympanic-membrane area is known): that times tm_area_m2]",
    }


def mat_bytes(arrays: dict) -> bytes:
    """A MATLAB 5 MAT-file of ``arrays`` with a fixed header (scipy writes its creation date there).

    Lists of strings become cell arrays of char, strings char arrays, numbers doubles.
    """
    import scipy.io  # lazy: scipy.io (docs/design.md, Import costs)

    converted = {}
    for key, value in arrays.items():
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            cell = np.empty((len(value), 1), dtype=object)
            cell[:, 0] = value
            converted[key] = cell
        elif key == "units_json":
            converted["units"] = _mat_struct(json.loads(value))
            converted[key] = value
        else:
            converted[key] = value
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, converted, format="5", long_field_names=True, oned_as="column")
    data = bytearray(buffer.getvalue())
    # Bytes 0-115 are the text description (with the date); 116-123 the subsystem offset, 124-127 version/endian.
    data[:116] = MAT_HEADER.encode("ascii").ljust(116, b" ")
    return bytes(data)


def _mat_struct(value: object):
    if isinstance(value, dict):
        return {_mat_field(k): _mat_struct(v) for k, v in value.items()}
    return value


def _mat_field(name: str):
    """A MATLAB field name: letters, digits, underscores, a letter first."""
    text = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return text if text[:1].isalpha() else f"f_{text}"


def npz_bytes(arrays: dict) -> bytes:
    """A NumPy ``.npz`` of ``arrays`` whose zip entries carry a fixed date (numpy's ``savez`` writes the time).

    Strings and lists of strings become unicode arrays, so ``numpy.load`` needs no pickle.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        archive.comment = NPZ_MARK
        for key, value in arrays.items():
            array = np.asarray(value)
            entry = io.BytesIO()
            np.lib.format.write_array(entry, array, allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_DATE)
            info.external_attr = 0o644 << 16
            archive.writestr(info, entry.getvalue())
    return buffer.getvalue()
