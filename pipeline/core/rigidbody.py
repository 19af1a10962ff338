"""Is a 3x3 matrix the inertia tensor of some rigid body?

The inertia tensor about the centre of mass of any body with mass m is
``I = tr(J) 1 - J`` with the second-moment tensor ``J = int r r^T dm``, which
is symmetric positive semi-definite. Hence ``I`` must be

* symmetric,
* positive definite (for a body that is not a line),
* triangle-inequal: each principal moment at most the sum of the other two
  (``I_1 + I_2 - I_3 = 2 J_3 >= 0``),
* no larger than the body allows: about any axis through the centre of mass
  the radius of gyration ``sqrt(I_k / m)`` is at most the largest distance of
  a point of the body from the centre of mass (its extent).

The seed's Table 4.3 MIC tensor fails the third test as printed
(Iyy + Izz < Ixx); read as the second-moment tensor J it gives a valid
inertia tensor (docs/design.md, Readings).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np


if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Iterable

TESTS = ("symmetric", "positive_definite", "triangle_inequality", "radius_of_gyration")


def check_inertia(
    inertia: npt.ArrayLike, mass: float | None = None, extent: float | None = None, rtol: float = 1e-9
) -> dict:
    """Test a candidate inertia tensor; name every test it fails.

    Parameters
    ----------
    inertia : (3, 3) array_like
        Tensor about the centre of mass, units M*L^2.
    mass : float, optional
        Body mass, units M; with ``extent`` enables the radius-of-gyration test.
    extent : float, optional
        Largest distance of the body from its centre of mass, units L.
    rtol : float
        Relative tolerance (to the trace) of the equalities.

    Returns
    -------
    dict
        ``valid`` (bool), ``failed`` (names of the failed tests, in the order
        of :data:`TESTS`), ``principal_moments`` (ascending eigenvalues of the
        symmetric part) and ``details`` (name -> one-line explanation for each
        test that ran).
    """
    inertia = np.asarray(inertia, dtype=np.float64)
    if inertia.shape != (3, 3) or not np.isfinite(inertia).all():
        return _result(False, ["symmetric"], np.full(3, np.nan), {"symmetric": "not a finite 3x3 matrix"})
    scale = max(abs(np.trace(inertia)), np.abs(inertia).max(), np.finfo(float).tiny)
    tol = rtol * scale
    details, failed = {}, []

    asymmetry = np.abs(inertia - inertia.T).max()
    _record("symmetric", asymmetry <= tol, f"max |I - I^T| = {asymmetry:.4g}", details, failed)

    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    _record(
        "positive_definite",
        moments[0] > tol,
        f"principal moments {', '.join(f'{m:.4g}' for m in moments)}",
        details,
        failed,
    )
    slack = moments[0] + moments[1] - moments[2]
    _record(
        "triangle_inequality",
        slack >= -tol,
        f"I1 + I2 - I3 = {slack:.4g} (must be >= 0)",
        details,
        failed,
    )
    if mass is not None and extent is not None:
        radius = np.sqrt(max(moments[2], 0.0) / mass) if mass > 0 else np.inf
        _record(
            "radius_of_gyration",
            radius <= extent * (1 + rtol),
            f"largest radius of gyration {radius:.4g} vs extent {extent:.4g}",
            details,
            failed,
        )
    return _result(not failed, failed, moments, details)


def _record(name: str, passed: bool, detail: str, details: dict[str, str], failed: list[str]):
    details[name] = ("pass: " if passed else "FAIL: ") + detail
    if not passed:
        failed.append(name)


def _result(valid: bool, failed: Iterable[str], moments: npt.NDArray[np.float64], details: dict[str, str]):
    return {"valid": bool(valid), "failed": list(failed), "principal_moments": moments.tolist(), "details": details}


def describe_failure(check: dict) -> str:
    """One line naming the failed tests and why."""
    return "; ".join(f"{name} ({check['details'][name][6:]})" for name in check["failed"])


def require_valid(
    inertia: npt.ArrayLike, mass: float | None = None, extent: float | None = None, what: str = "inertia tensor"
) -> dict:
    """Raise a ``ValueError`` naming the failed test if ``inertia`` is no rigid body's.

    Returns
    -------
    dict
        The passing result of :func:`check_inertia`.
    """
    check = check_inertia(inertia, mass=mass, extent=extent)
    if not check["valid"]:
        raise ValueError(f"{what} is not that of a rigid body: {describe_failure(check)}")
    return check


def inertia_from_second_moment(second_moment: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Inertia tensor ``tr(J) 1 - J`` from the second-moment tensor ``J = int r r^T dm``, (..., 3, 3): over leading axes."""
    second_moment = np.asarray(second_moment, dtype=np.float64)
    return np.trace(second_moment, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - second_moment
