"""The circulatory (antisymmetric) part of K and D, applied in MuJoCo by a passive-force callback.

A force element's matrix need not be symmetric (the annular ligament's
Table 4.6 stiffness is not), so neither are the assembled K and D. The MJCF's
fixed tendons carry their symmetric parts exactly (:mod:`pipeline.dynamics.mjcf`),
but no passive MJCF element carries the antisymmetric parts ``K_a = (K - K^T) / 2``
and ``D_a = (D - D^T) / 2``: a tendon's or an actuator's force acts along the
gradient of its own length, so every MJCF spring is symmetric in joint space.
``chain.xml`` therefore carries the two matrices as MuJoCo custom numeric
fields, :data:`NUMERIC_STIFFNESS` and :data:`NUMERIC_DAMPING` (81 numbers
each, row-major, rows and columns in MuJoCo's dof order, which is the model's
coordinate order; SI, the units of K and D), and this module applies them::

    import mujoco
    from pipeline.dynamics import mujoco_callback

    model = mujoco.MjModel.from_xml_path("chain.xml")   # load first: see "Loading" below
    data = mujoco.MjData(model)
    with mujoco_callback.installed():          # or install() ... uninstall()
        mujoco.mj_step(model, data)            # every integrator, mj_forward, mjd_transitionFD

Without the pipeline, the same in plain MuJoCo::

    Ka = model.numeric("circulatory_stiffness").data.reshape(9, 9)
    Da = model.numeric("circulatory_damping").data.reshape(9, 9)
    def passive(m, d): d.qfrc_passive[:] -= Ka @ d.qpos + Da @ d.qvel
    mujoco.set_mjcb_passive(passive)

Why a passive-force callback (``mujoco.set_mjcb_passive``)
------------------------------------------------------------
* The circulatory force belongs to the force elements and depends on the
  state alone, so it goes where MuJoCo puts the elements' forces,
  ``qfrc_passive`` (beside the tendons' springs and dampers). MuJoCo calls the
  callback inside every evaluation of the dynamics: each ``mj_step`` of every
  integrator (each of RK4's four stages), ``mj_forward``, and its own
  finite-difference derivatives (``mjd_transitionFD``), so its linearization
  includes ``-K_a`` and ``-D_a``.
* ``qfrc_applied`` written before each step would be held over an RK4 step,
  would be missed by ``mjd_transitionFD`` (which perturbs the state, not the
  applied force) and is the user's own input channel. ``mjcb_control`` is
  where a user's controller goes.
* The cost: a Python callback per evaluation (about 10 us a step, measured in
  docs/exports.md), and MuJoCo's callbacks are process-global. :func:`install`
  therefore installs one dispatcher that applies the matrices of each model
  that has the fields (read once per model) and leaves every other model
  alone, and it chains: a passive callback installed before it is still
  called. ``D_a`` is applied explicitly by every integrator (MuJoCo's implicit
  integrators treat only the tendons' and joints' own damping implicitly).

Loading
-------
MuJoCo's Python bindings cannot compile a model while any Python callback is
installed (mujoco 4.2: ``MjModel.from_xml_path`` fails with "engine error:
Python exception raised", because the compiler runs the pipeline on a model
that has no Python object yet). Load every model first, then install; or
load through :func:`load_model`, which says so in one line. :func:`installed`
holds :data:`LOCK` for its block and :func:`load_model` compiles under it,
so threads that use this module never compile while another has the
callback installed (their MuJoCo work is serialized).

Coordinates
-----------
The MJCF has no free or ball joint: ``nq = nv = 9``, ``qpos`` is each joint's
displacement (m) or angle (rad) from the rest pose qpos = 0, in the order of
:data:`pipeline.dynamics.assembly.COORDINATES`, and ``qvel`` its rate. At rest
the joint velocities are q' exactly and the hinges' Kardan angles (x-y-z) are
the model's small angles to first order; the tendons are linear in qpos as
well. So ``-K_a qpos - D_a qvel`` is the model's circulatory force to the
order the linear model has, and MuJoCo's linearization at rest with the
callback is the model's ``M``, ``D``, ``K`` (checked by
:func:`pipeline.dynamics.mjcf.mujoco_check` at every export).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import contextlib
import threading
import weakref

import numpy as np

if TYPE_CHECKING:
    import os
    from collections.abc import Iterator

    import mujoco
    import numpy.typing as npt

#: Custom numeric fields of chain.xml: K_a (N/m, N/rad, N, N*m/rad as in K) and D_a (the units of D), row-major.
NUMERIC_STIFFNESS = "circulatory_stiffness"
NUMERIC_DAMPING = "circulatory_damping"

#: Held by :func:`installed` for its block and by :func:`load_model` while compiling (re-entrant).
LOCK = threading.RLock()
_state = {"count": 0, "previous": None}
_matrices = weakref.WeakKeyDictionary()  # model -> (K_a, D_a) or None
_skipped = weakref.WeakSet()  # models the dispatcher leaves alone (skipped())


def circulatory_matrices(model: mujoco.MjModel) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
    """``(K_a, D_a)`` of a loaded model, or None when it has neither field.

    Parameters
    ----------
    model : mujoco.MjModel

    Returns
    -------
    tuple of (nv, nv) float, or None
        K_a (the units of K: N/m, N/rad, N, N*m/rad by block) and D_a (those
        of D); a missing one of the two fields is zero.

    Raises
    ------
    ValueError
        A field that is not nv x nv numbers, or a model whose qpos is not its
        qvel's coordinates (``nq != nv``: a free or ball joint's quaternion).
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    found = {}
    for name in (NUMERIC_STIFFNESS, NUMERIC_DAMPING):
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        if index >= 0:
            start, size = int(model.numeric_adr[index]), int(model.numeric_size[index])
            if size != model.nv * model.nv:
                raise ValueError(f"custom numeric {name!r} holds {size} numbers, not nv^2 = {model.nv**2}")
            found[name] = np.array(model.numeric_data[start : start + size], dtype=np.float64).reshape(
                model.nv, model.nv
            )
    if not found:
        return None
    if model.nq != model.nv:
        raise ValueError(
            f"the circulatory force needs qpos in qvel's coordinates, but nq = {model.nq}, nv = {model.nv}"
        )
    zero = np.zeros((model.nv, model.nv))
    return found.get(NUMERIC_STIFFNESS, zero), found.get(NUMERIC_DAMPING, zero)


def circulatory_force(model: mujoco.MjModel, data: mujoco.MjData) -> npt.NDArray[np.float64]:
    """``-K_a qpos - D_a qvel``: the generalized force of the antisymmetric parts, (nv,) N and N*m (zeros without them)."""
    matrices = _cached(model)
    if matrices is None:
        return np.zeros(model.nv)
    stiffness, damping = matrices
    return -(stiffness @ data.qpos + damping @ data.qvel)


def _cached(model: mujoco.MjModel):
    try:
        return _matrices[model]
    except KeyError:
        matrices = circulatory_matrices(model)
        _matrices[model] = matrices
        return matrices


def passive_callback(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """The ``mjcb_passive`` dispatcher: adds :func:`circulatory_force` to ``qfrc_passive``, then calls the previous callback."""
    matrices = None if model in _skipped else _cached(model)
    if matrices is not None:
        stiffness, damping = matrices
        data.qfrc_passive[:] -= stiffness @ data.qpos + damping @ data.qvel
    previous = _state["previous"]
    if previous is not None:
        previous(model, data)


def install() -> None:
    """Install :func:`passive_callback` as MuJoCo's passive-force callback (process-wide; counted, idempotent).

    A passive callback that was installed before is kept and called after the
    circulatory force; installing again only counts (the force is never added
    twice). Each :func:`install` is undone by one :func:`uninstall`.
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    with LOCK:
        current = mujoco.get_mjcb_passive()
        if current is not passive_callback:
            _state["previous"] = current
            mujoco.set_mjcb_passive(passive_callback)
        _state["count"] += 1


def uninstall() -> None:
    """Undo one :func:`install`; the last one puts back the passive callback that was there before."""
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    with LOCK:
        if _state["count"] == 0:
            return
        _state["count"] -= 1
        if _state["count"] == 0:
            if mujoco.get_mjcb_passive() is passive_callback:
                mujoco.set_mjcb_passive(_state["previous"])
            _state["previous"] = None


@contextlib.contextmanager
def installed() -> Iterator[None]:
    """:func:`install` for the duration of a ``with`` block, holding :data:`LOCK` (other threads' blocks wait)."""
    with LOCK:
        install()
        try:
            yield
        finally:
            uninstall()


def load_model(path: os.PathLike | str) -> mujoco.MjModel:
    """``mujoco.MjModel.from_xml_path`` under :data:`LOCK`.

    Raises
    ------
    ValueError
        One line, when MuJoCo refuses to compile because a Python passive
        callback is installed (see "Loading" above).
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    with LOCK:
        try:
            return mujoco.MjModel.from_xml_path(str(path))
        except ValueError as error:
            if "Python exception raised" in str(error) and mujoco.get_mjcb_passive() is not None:
                raise ValueError(
                    f"{path}: MuJoCo cannot compile a model while a Python passive callback is "
                    "installed; load it before pipeline.dynamics.mujoco_callback.install() or "
                    "outside installed()"
                ) from None
            raise


@contextlib.contextmanager
def skipped(model: mujoco.MjModel) -> Iterator[None]:
    """Inside the block the dispatcher leaves ``model`` alone: MuJoCo sees the file alone, whoever installed the callback.

    Per model, so other threads' models keep their circulatory force; not
    re-entrant for one model.
    """
    _skipped.add(model)
    try:
        yield
    finally:
        _skipped.discard(model)
