"""The excitation, one rule set: the force ``F sin(2 pi f t)`` that drives the model (seed eq. 4.6, Table 4.7).

An excitation is a force at a marker of one body (MIC or stapes), along a
direction, with a peak amplitude F (N) and a frequency f (Hz). It comes from

* the seed's Table 4.7 (``[model] excitation = "table-4.7"``): 0.748e-6 N at
  1000 Hz;
* a sound pressure level on the effective tympanic-membrane area
  (``excitation = "spl"``, the default; ``spl_db``, ``tm_area_mm2`` or the
  species' values, or ``--spl-db``): the peak ``sqrt(2) p_rms A`` of
  :func:`pipeline.dynamics.parameters.force_from_spl`, at 1000 Hz;
* a model-input file's ``excitation`` object (``model_input.json``).

Both built ones act at the umbo KH7 on the MIC along +y (:func:`standard`);
:func:`of_settings` is the choice of specimen.toml. Every excitation goes
through :func:`normalized`, the one check: ``marker`` a marker of the model
input, ``body`` MIC or stapes, ``direction`` three finite numbers, not all
zero (only its sense counts: it is made a unit vector), ``amplitude`` N and
``frequency`` Hz finite and positive; other keys (``amplitude_source``) are
kept. Inside the code an excitation is the normalized dict, whose amplitude
is ``amplitude_N`` and frequency ``frequency_Hz``; in a model-input file they
are ``amplitude`` and ``frequency`` (:data:`FILE_KEYS`, :func:`file_form`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core import seed, specimen
from . import input_rules, parameters

if TYPE_CHECKING:
    pass

#: The keys of a model-input file's excitation (docs/design.md, "Model input").
FILE_KEYS = ("marker", "body", "direction", "amplitude", "frequency")
#: The file's keys renamed inside the code (with their units).
RENAMED = {"amplitude": "amplitude_N", "frequency": "frequency_Hz"}

#: The marker, body and direction of the built excitations: the umbo, along +y (seed eq. 4.6).
UMBO = ("KH7", "MIC", [0.0, 1.0, 0.0])


def normalized(given: object, markers: dict | None = None) -> dict:
    """The checked excitation, in the code's names.

    Parameters
    ----------
    given : dict
        A model input's ``excitation``: ``marker``, ``body``, ``direction``
        [3], ``amplitude`` N (peak), ``frequency`` Hz, and any other keys.
    markers : dict, optional
        The model input's markers; when given, ``marker`` must be one of them.

    Returns
    -------
    dict
        ``marker``, ``body``, ``direction`` (unit, list of 3),
        ``amplitude_N``, ``frequency_Hz``, then the other keys given, in
        their order.
    """
    if not isinstance(given, dict):
        raise ValueError(f"excitation must be an object with {', '.join(FILE_KEYS)}")
    input_rules.require_keys(given, FILE_KEYS, "excitation")
    for key in ("marker", "body"):
        input_rules.name(given[key], f"excitation {key}")
    if markers is not None and given["marker"] not in markers:
        raise ValueError(f"excitation: unknown marker {given['marker']!r}")
    if given["body"] not in input_rules.BODIES:
        raise ValueError(
            f"excitation: unknown body {given['body']!r}; the force acts on {' or '.join(input_rules.BODIES)}"
        )
    direction = input_rules.finite_array(given["direction"], "excitation direction", shape=(3,))
    length = np.linalg.norm(direction)
    if not length > 0:
        raise ValueError("excitation direction has zero length")
    amplitude = input_rules.finite_array(given["amplitude"], "excitation amplitude", shape=())
    if not amplitude > 0:
        raise ValueError(f"excitation amplitude must be positive, got {float(amplitude):g} N")
    frequency = input_rules.finite_array(given["frequency"], "excitation frequency", shape=())
    if not frequency > 0:
        raise ValueError(f"excitation frequency must be positive, got {float(frequency):g} Hz")
    excitation = {
        "marker": given["marker"],
        "body": given["body"],
        "direction": (direction / length).tolist(),
        "amplitude_N": float(amplitude),
        "frequency_Hz": float(frequency),
    }
    for key, value in given.items():
        if key not in FILE_KEYS and key not in excitation:
            excitation[key] = value
    return excitation


def file_form(excitation: dict) -> dict:
    """A normalized excitation as a model-input file holds it: ``amplitude`` and ``frequency`` (N, Hz)."""
    names = {code: file for file, code in RENAMED.items()}
    return {names.get(key, key): value for key, value in excitation.items()}


def standard(
    spl_db: float | None = None, tm_area_mm2: float | None = None, marker: str = UMBO[0], body: str = UMBO[1]
) -> dict:
    """The built excitation along +y: Table 4.7's without a level, else a level's on an area.

    Parameters
    ----------
    spl_db : float, optional
        Sound pressure level, dB SPL (rms).
    tm_area_mm2 : float, optional
        Effective tympanic-membrane area, mm^2; given with ``spl_db`` or not at all.
    marker, body : str
        Where the force acts (default the umbo KH7 on the MIC).

    Returns
    -------
    dict
        The excitation in the form :func:`normalized` gives, its
        ``amplitude_source`` saying where the amplitude comes from; the
        frequency is Table 4.7's. ``marker`` and ``body`` are checked where
        the excitation is used (:func:`pipeline.dynamics.assembly.assemble`).
    """
    table = seed.load_table("table_4_7")
    if spl_db is None and tm_area_mm2 is None:
        amplitude = table["amplitude_N"]
        source = (
            "seed Table 4.7 as printed (0.748e-6 N; docs/design.md: 94 dB SPL on 23.9 mm^2 is a peak force of "
            "3.39e-5 N, 2.40e-5 N rms)"
        )
    else:
        if spl_db is None or tm_area_mm2 is None:
            raise ValueError("give both spl_db and tm_area_mm2, or neither (Table 4.7)")
        amplitude = parameters.force_from_spl(spl_db, tm_area_mm2)
        source = (
            f"{spl_db:g} dB SPL ({parameters.pressure_rms_pa(spl_db):.4g} Pa rms, peak sqrt 2 times it) on an "
            f"effective tympanic-membrane area of {tm_area_mm2:g} mm^2"
        )
    return {
        "marker": marker,
        "body": body,
        "direction": list(UMBO[2]),
        "amplitude_N": float(amplitude),
        "frequency_Hz": float(table["frequency_Hz"]),
        "amplitude_source": source,
    }


def of_settings(choice: str, sound: dict, spl_db: float | None = None) -> tuple[dict, float | None]:
    """The excitation specimen.toml's ``[model] excitation`` chooses, and the level it is driven at.

    Parameters
    ----------
    choice : str
        One of specimen.toml's words (:data:`pipeline.core.specimen.CHOICES`): ``"spl"`` (the level ``sound["spl_db"]`` on ``sound["tm_area_effective_mm2"]``)
        or ``"table-4.7"`` (the seed's force).
    sound : dict
        :func:`pipeline.dynamics.model_input.acoustics` (the level and the
        area, the settings' or the species').
    spl_db : float, optional
        A level given on the command line: it wins over ``choice``.

    Returns
    -------
    excitation : dict
        :func:`normalized`.
    level : float or None
        The level (dB SPL) the excitation comes from; None for Table 4.7.
    """
    if spl_db is not None or choice == "spl":
        return standard(sound["spl_db"], sound["tm_area_effective_mm2"]), sound["spl_db"]
    if choice == "table-4.7":
        return standard(), None
    words = " or ".join(repr(word) for word in specimen.CHOICES["model.excitation"])
    raise ValueError(f"[model] excitation must be {words}")


def with_level(given: dict, spl_db: float, tm_area_mm2: float) -> dict:
    """A model-input file's excitation with the amplitude of a level (the file mode's ``--spl-db``).

    The level's excitation (:func:`standard`, at the given marker and body,
    KH7 on the MIC by default) replaces the given one's keys; the given
    object's other keys stay. Returns the file form (:func:`file_form`).
    """
    return {
        **given,
        **file_form(standard(spl_db, tm_area_mm2, given.get("marker", UMBO[0]), given.get("body", UMBO[1]))),
    }


def file_mode(given: dict, spl_db: float | None, tm_area_mm2: float | None) -> dict:
    """The excitation of stage 06's file mode: :func:`with_level` when a level or an area is given, else the given
    object (marked, in place, as given in the model input unless it says where its amplitude is from)."""
    if spl_db is not None or tm_area_mm2 is not None:
        return with_level(given, spl_db, tm_area_mm2)
    given.setdefault("amplitude_source", "as given in the model input")
    return given
