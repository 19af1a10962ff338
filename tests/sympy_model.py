"""An independent derivation of the 9-DOF linear middle-ear model with sympy.

This is the test oracle for ``pipeline.dynamics.assembly.assemble``. ``derive`` does *not*
use the small-motion formula of docs/design.md (K = sum G^T K_e G; that formula is
here only as ``small_motion_formula``, to say on a failure which side it agrees
with); it builds the nonlinear multibody system with ``sympy.physics.mechanics``
and linearizes it:

* ``N`` is the ground (model) frame, origin ``O``.
* MIC frame: body-fixed x-y-z rotations (Kardan angles) by alpha, beta, gamma,
  ``orient_body_fixed(N, (alpha, beta, gamma), "XYZ")``.
* Stapes frame: alpha about N.x giving an intermediate frame S1, then gamma about
  the current z axis S1.z (body-fixed x then z).
* Centres of gravity: ``O + c + displacement`` (MIC: x, y, z along N; stapes: y
  along N only). Generalized speeds u = q' (kinematic differential equations
  q' - u = 0).
* Each element marker P becomes one point per body: fixed in the body at its
  reference offset ``P - c`` (components along the body axes, which equal the
  model axes in the reference state), or ``O + P`` for the ground. Velocities by
  ``v2pt_theory``.
* Relative motion of an element from body A to body B:
  dr = vector from A's point to B's point, components in N (exact, nonlinear);
  dphi = relative rotation measure of B with respect to A from the relative
  direction cosine matrix R = A.dcm(B) (columns: B's axes in A's components):
  ``"skew"``  : vee((R - R^T) / 2) = sin(angle) * axis  (default), or
  ``"kardan"``: the x-y-z Kardan angles of R.
  Both have the first-order term theta_B - theta_A. de/dt is sympy's time
  derivative of these expressions (q' replaced by u).
* Loads: force -(K_e e + C_e de/dt)[0:3] (components in N) on B's point and its
  opposite on A's point; torque -(K_e e + C_e de/dt)[3:6] (components in N) on B's
  frame and its opposite on A's frame. Excitation: amplitude * f * unit direction
  (in N) on the excitation marker's point carried by the excitation body, with f
  a plain symbol standing for the time function f(t).
* ``KanesMethod`` gives M(q) u' = F(q, u, f). Linearized at q = 0, u = 0, f = 0
  (checked to be an equilibrium, F = 0 there):
  M = M(0), K = -dF/dq, D = -dF/du, h = dF/df, all at 0.

Numbers are substituted for every parameter up front, only q, u and f stay
symbolic, so that the derivation runs in seconds: the geometry (centres of
gravity, markers) as exact rationals of the given floats, so that every element's
relative motion is exactly zero at q = 0; masses, inertias, stiffnesses and
dampings as sympy Floats. The Jacobians at 0 are complex-step derivatives of
the compiled F (exact to rounding; ``System._jacobian_at_zero``).
"""

from __future__ import annotations

import numpy as np
import sympy as sp
import sympy.physics.mechanics as me

COORDINATES = (
    "x_MIC",
    "y_MIC",
    "z_MIC",
    "alpha_MIC",
    "beta_MIC",
    "gamma_MIC",
    "y_stapes",
    "alpha_stapes",
    "gamma_stapes",
)

# Which generalized coordinates move each body (index into q), by component.
MIC_TRANSLATION = (0, 1, 2)
MIC_ROTATION = (3, 4, 5)
STAPES_TRANSLATION_Y = 6
STAPES_ROTATION = (7, 8)  # alpha (x), gamma (z)


def as_matrix6(value):
    """A 6-vector means the diagonal matrix (eq. 4.4); a 6x6 is used as given (eq. 4.3)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == (6,):
        return np.diag(arr)
    if arr.shape == (6, 6):
        return arr
    raise ValueError(f"stiffness/damping must be a 6-vector or 6x6, got shape {arr.shape}")


def _exact(values):
    """Floats as exact rationals, so that c + (P - c) - P is exactly zero at q = 0."""
    return [sp.Rational(float(v)) for v in values]


def _vec(frame, comps):
    return sum((c * b for c, b in zip(comps, (frame.x, frame.y, frame.z))), me.Vector(0))


def _vee_skew(R):
    return sp.Matrix([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2


def _kardan_xyz(R):
    # R = Rx(a) Ry(b) Rz(c): R02 = sin b, R12 = -sin a cos b, R22 = cos a cos b,
    # R01 = -cos b sin c, R00 = cos b cos c.
    return sp.Matrix([sp.atan2(-R[1, 2], R[2, 2]), sp.asin(R[0, 2]), sp.atan2(-R[0, 1], R[0, 0])])


class System:
    """The nonlinear multibody system of one model input (numbers substituted)."""

    def __init__(self, model_input, rotation_measure="skew"):
        if rotation_measure not in ("skew", "kardan"):
            raise ValueError(rotation_measure)
        self.rotation_measure = rotation_measure
        t = me.dynamicsymbols._t
        self.q = q = list(me.dynamicsymbols("q0:9"))
        self.u = u = list(me.dynamicsymbols("u0:9"))
        self.f = sp.Symbol("f")
        self.qd_to_u = {qi.diff(t): ui for qi, ui in zip(q, u)}

        N = self.N = me.ReferenceFrame("N")
        O = self.O = me.Point("O")
        O.set_vel(N, 0)

        mic = me.ReferenceFrame("MICf")
        mic.orient_body_fixed(N, (q[3], q[4], q[5]), "XYZ")
        mic.set_ang_vel(N, mic.ang_vel_in(N).subs(self.qd_to_u))
        s1 = me.ReferenceFrame("S1")
        s1.orient_axis(N, N.x, q[7])
        sta = me.ReferenceFrame("STf")
        sta.orient_axis(s1, s1.z, q[8])
        s1.set_ang_vel(N, u[7] * N.x)
        sta.set_ang_vel(s1, u[8] * s1.z)

        bodies = model_input["bodies"]
        self.c = {name: _exact(bodies[name]["center_of_mass"]) for name in ("MIC", "stapes")}
        c_mic = O.locatenew("cMIC", _vec(N, self.c["MIC"]) + q[0] * N.x + q[1] * N.y + q[2] * N.z)
        c_mic.set_vel(N, u[0] * N.x + u[1] * N.y + u[2] * N.z)
        c_sta = O.locatenew("cSTA", _vec(N, self.c["stapes"]) + q[6] * N.y)
        c_sta.set_vel(N, u[6] * N.y)

        self.frames = {"ground": N, "MIC": mic, "stapes": sta}
        self.cg = {"MIC": c_mic, "stapes": c_sta}

        self.bodies = []
        for name in ("MIC", "stapes"):
            frame, cg = self.frames[name], self.cg[name]
            inertia = np.asarray(bodies[name]["inertia"], dtype=float)
            basis = (frame.x, frame.y, frame.z)
            dyadic = sum(
                (sp.Float(float(inertia[i, j])) * (basis[i] | basis[j]) for i in range(3) for j in range(3)),
                me.Dyadic(0),
            )
            self.bodies.append(me.RigidBody(name, cg, frame, sp.Float(float(bodies[name]["mass"])), (dyadic, cg)))

        self.markers = {k: _exact(v) for k, v in model_input["markers"].items()}
        self.loads = []
        self.element_e = {}
        for element in model_input["elements"]:
            self._add_element(element)
        self._add_excitation(model_input["excitation"])

    # -- points carried by a body -------------------------------------------------
    def carried_point(self, body, marker, tag):
        P = self.markers[marker]
        if body == "ground":
            point = self.O.locatenew(f"{marker}_{tag}_ground", _vec(self.N, P))
            point.set_vel(self.N, 0)
            return point
        frame, cg = self.frames[body], self.cg[body]
        point = cg.locatenew(f"{marker}_{tag}_{body}", _vec(frame, [p - c for p, c in zip(P, self.c[body])]))
        point.v2pt_theory(cg, self.N, frame)
        return point

    def relative_motion(self, body_a, body_b, marker, tag):
        """e = [dr; dphi] (nonlinear, in q) of B's frame relative to A's frame at the marker."""
        pa = self.carried_point(body_a, marker, tag + "a")
        pb = self.carried_point(body_b, marker, tag + "b")
        dr = pb.pos_from(pa).to_matrix(self.N)
        R = self.frames[body_a].dcm(self.frames[body_b])
        dphi = _vee_skew(R) if self.rotation_measure == "skew" else _kardan_xyz(R)
        return pa, pb, sp.Matrix.vstack(dr, dphi)

    def _add_element(self, element):
        a, b, marker = element["body_a"], element["body_b"], element["marker"]
        pa, pb, e = self.relative_motion(a, b, marker, element["name"])
        edot = e.diff(me.dynamicsymbols._t).subs(self.qd_to_u)
        self.element_e[element["name"]] = e
        Ke = sp.Matrix(as_matrix6(element["stiffness"]).tolist())
        Ce = sp.Matrix(as_matrix6(element["damping"]).tolist())
        w = -(Ke * e + Ce * edot)  # force and moment on B, components in N
        force = w[0] * self.N.x + w[1] * self.N.y + w[2] * self.N.z
        torque = w[3] * self.N.x + w[4] * self.N.y + w[5] * self.N.z
        if b != "ground":
            self.loads += [(pb, force), (self.frames[b], torque)]
        if a != "ground":
            self.loads += [(pa, -force), (self.frames[a], -torque)]

    def _add_excitation(self, excitation):
        direction = np.asarray(excitation["direction"], dtype=float)
        direction = direction / np.linalg.norm(direction)
        point = self.carried_point(excitation["body"], excitation["marker"], "excitation")
        self.loads.append(
            (point, float(excitation["amplitude"]) * self.f * _vec(self.N, [sp.Float(d) for d in direction]))
        )

    # -- equations of motion and their linearization ---------------------------------
    def equations(self):
        """KanesMethod: mass matrix M(q) and forcing F(q, u, f) of M(q) u' = F."""
        kd = [qi.diff(me.dynamicsymbols._t) - ui for qi, ui in zip(self.q, self.u)]
        kane = me.KanesMethod(self.N, q_ind=self.q, u_ind=self.u, kd_eqs=kd)
        kane.kanes_equations(self.bodies, self.loads)
        return kane.mass_matrix, kane.forcing

    def linearize(self):
        mass, forcing = self.equations()
        zero = {**{qi: 0 for qi in self.q}, **{ui: 0 for ui in self.u}, self.f: 0}

        def num(expr):
            return np.array(sp.Matrix(expr).xreplace(zero).evalf(), dtype=float)

        # The reference state must be an equilibrium (no preload): every element's
        # relative motion vanishes exactly there (exact rational geometry).
        for name, e in self.element_e.items():
            if any(v != 0 for v in e.xreplace(zero)):
                raise AssertionError(f"element {name}: e(q=0) = {list(e.xreplace(zero))} is not zero")
        jacobian = self._jacobian_at_zero(forcing, zero)
        K, D, h = -jacobian[:, :9], -jacobian[:, 9:18], jacobian[:, 18]
        residual = num(forcing).ravel()
        scale = np.abs(K).max() * 1e-3 + np.abs(D).max() + 1e-300
        if np.abs(residual).max() > 1e-12 * scale:
            raise AssertionError(f"q = 0, u = 0 is not an equilibrium: F = {residual}")
        return {"M": num(mass), "K": K, "D": D, "h": h, "coordinates": list(COORDINATES)}

    def _jacobian_at_zero(self, forcing, zero):
        """dF/d(q, u, f) at 0, (9, 19).

        With the skew measure F holds only polynomials, sines and cosines, which
        are analytic: the complex step ``Im F(i h e_k) / h`` (h = 1e-30) is the
        derivative to rounding, with no cancellation (Squire and Trapp 1998),
        from one compiled F (``lambdify`` with common subexpressions). It agrees
        with the symbolic Jacobian to 3e-15 (seed 0) at a third of the cost. The
        Kardan measure's atan2 is not analytic in numpy, so there the Jacobian is
        symbolic, one variable at a time (all others set to 0 first, which
        collapses the trigonometry).
        """
        variables = [*self.q, *self.u, self.f]
        if self.rotation_measure == "skew":
            compiled = sp.lambdify([variables], forcing, modules="numpy", cse=True)
            step = 1e-30
            columns = []
            for k in range(len(variables)):
                x = np.zeros(len(variables), dtype=complex)
                x[k] = 1j * step
                columns.append(np.asarray(compiled(x), dtype=complex).ravel().imag / step)
            return np.column_stack(columns)
        expr = sp.Matrix(forcing)
        cols = []
        for v in variables:
            others = {k: 0 for k in zero if k != v}
            cols.append(expr.xreplace(others).diff(v).xreplace({v: 0}))
        return np.array(sp.Matrix.hstack(*cols).evalf(), dtype=float)


def chain_frames():
    """The generalized coordinates q0..q8 and the frames ground, MIC, stapes as :class:`System` orients them."""
    q = list(me.dynamicsymbols("q0:9"))
    N = me.ReferenceFrame("N")
    mic = me.ReferenceFrame("MICf")
    mic.orient_body_fixed(N, (q[3], q[4], q[5]), "XYZ")
    s1 = me.ReferenceFrame("S1")
    s1.orient_axis(N, N.x, q[7])
    sta = me.ReferenceFrame("STf")
    sta.orient_axis(s1, s1.z, q[8])
    return q, {"ground": N, "MIC": mic, "stapes": sta}


def rotation_measure_derivatives(body_a, body_b, rotation_measure, at):
    """The relative rotation dphi of B's frame to A's: its derivative at q = 0, and its value at ``at``.

    Returns
    -------
    first : (3, 9) float
        d dphi / dq at q = 0 (each column with the other coordinates zeroed first).
    value : (3,) float
        dphi at q = ``at`` (9 numbers).
    """
    q, frames = chain_frames()
    R = frames[body_a].dcm(frames[body_b])
    dphi = _vee_skew(R) if rotation_measure == "skew" else _kardan_xyz(R)
    first = np.array(
        [[float(c.xreplace({qj: 0 for qj in q if qj != qi}).diff(qi).xreplace({qi: 0})) for qi in q] for c in dphi]
    )
    value = np.array([float(c.xreplace(dict(zip(q, map(sp.Float, at))))) for c in dphi])
    return first, value


def derive(model_input, rotation_measure="skew"):
    """M, D, K (9x9), h (9) of the linear model, from the nonlinear sympy system."""
    return System(model_input, rotation_measure).linearize()


def small_motion_formula(model_input):
    """docs/design.md's closed form K = sum G^T K_e G etc. (a second opinion for diagnostics only)."""
    bodies, markers = model_input["bodies"], model_input["markers"]

    def motion(body, P):
        # 6x9 map q -> [displacement of the carried point; rotation] at first order.
        G = np.zeros((6, 9))
        if body == "ground":
            return G
        c = np.asarray(bodies[body]["center_of_mass"], dtype=float)
        r = np.asarray(P, dtype=float) - c
        rx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        if body == "MIC":
            G[0:3, 0:3] = np.eye(3)
            G[0:3, 3:6] = -rx  # theta x r = -r x theta
            G[3:6, 3:6] = np.eye(3)
        else:
            G[1, 6] = 1.0
            G[0:3, 7] = -rx[:, 0]
            G[0:3, 8] = -rx[:, 2]
            G[3, 7] = 1.0
            G[5, 8] = 1.0
        return G

    K = np.zeros((9, 9))
    D = np.zeros((9, 9))
    for el in model_input["elements"]:
        P = markers[el["marker"]]
        G = motion(el["body_b"], P) - motion(el["body_a"], P)
        K += G.T @ as_matrix6(el["stiffness"]) @ G
        D += G.T @ as_matrix6(el["damping"]) @ G
    M = np.zeros((9, 9))
    mic, sta = bodies["MIC"], bodies["stapes"]
    M[0:3, 0:3] = mic["mass"] * np.eye(3)
    M[3:6, 3:6] = np.asarray(mic["inertia"], dtype=float)
    M[6, 6] = sta["mass"]
    Is = np.asarray(sta["inertia"], dtype=float)
    M[np.ix_([7, 8], [7, 8])] = Is[np.ix_([0, 2], [0, 2])]
    ex = model_input["excitation"]
    d = np.asarray(ex["direction"], dtype=float)
    d = d / np.linalg.norm(d)
    G = motion(ex["body"], markers[ex["marker"]])
    h = G.T @ np.concatenate([ex["amplitude"] * d, np.zeros(3)])
    return {"M": M, "D": D, "K": K, "h": h, "coordinates": list(COORDINATES)}
