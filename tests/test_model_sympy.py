"""pipeline.dynamics.assembly.assemble against an independent sympy.physics.mechanics derivation.

The oracle (tests/sympy_model.py) builds the nonlinear 9-DOF system (Kardan x-y-z
MIC frame, x-then-z stapes frame, body-carried marker points, force elements from
the nonlinear relative motion) with KanesMethod and linearizes it at q = 0. The
hand-checkable cases below pin the signs and the orientation of non-symmetric
element matrices, for both the oracle and the pipeline, with readable messages.
"""

import copy
import functools

import numpy as np
import pytest

import sympy  # noqa: F401  (required, not optional: it is in the test extra)

import sympy_model as oracle

COORDS = oracle.COORDINATES
IDX = {name: i for i, name in enumerate(COORDS)}
L_REF = 1e-3  # m: a rotation theta is compared as the displacement L_REF * theta
SCALE = 1 / np.array([1, 1, 1, L_REF, L_REF, L_REF, 1, L_REF, L_REF])
RTOL = 1e-9

# docs/design.md's element table: (name, marker, body_a, body_b, full 6x6?)
ELEMENTS = [
    ("musculus_tensor_tympani", "KH4", "ground", "MIC", False),
    ("lig_mallei_anterius", "KH5", "ground", "MIC", False),
    ("lig_mallei_laterale", "KH6", "ground", "MIC", False),
    ("lig_incudis_posterius", "KA1", "ground", "MIC", False),
    ("incudostapedial_joint", "KAS", "MIC", "stapes", False),
    ("musculus_stapedius", "KS2", "ground", "stapes", False),
    ("lig_annulare", "KAR", "ground", "stapes", True),
    ("tympanic_membrane", "KH7", "ground", "MIC", True),
]


def oracle_for_seed(seed, rotation_measure="skew"):
    # Through one positional key, so that oracle_for_seed(1) and
    # oracle_for_seed(1, "skew") share one derivation (7 s each).
    return _oracle_for_seed(seed, rotation_measure)


@functools.lru_cache(maxsize=None)
def _oracle_for_seed(seed, rotation_measure):
    return oracle.derive(random_model_input(seed), rotation_measure)


def assemble(model_input):
    from pipeline.dynamics.assembly import assemble as pipeline_assemble

    result = pipeline_assemble(copy.deepcopy(model_input))
    out = {k: np.asarray(result[k], dtype=float) for k in ("M", "D", "K", "h")}
    out["coordinates"] = list(result["coordinates"])
    return out


# -- model inputs -----------------------------------------------------------------------
def _loguniform(rng, lo, hi, size=None):
    return np.exp(rng.uniform(np.log(lo), np.log(hi), size))


def _random_inertia(rng, trace_j):
    # A valid rigid-body inertia from a random positive second-moment tensor J.
    a = rng.normal(size=(3, 3))
    j = a @ a.T + 0.05 * np.eye(3)
    j *= trace_j / np.trace(j)
    return np.trace(j) * np.eye(3) - j


def random_model_input(seed):
    rng = np.random.default_rng(seed)
    bodies = {}
    for name in ("MIC", "stapes"):
        bodies[name] = {
            "mass": float(_loguniform(rng, 1e-6, 1e-5)),
            "center_of_mass": rng.uniform(-1.5e-3, 1.5e-3, 3).tolist(),
            "inertia": _random_inertia(rng, _loguniform(rng, 1e-13, 1e-11)).tolist(),
        }
    markers = {m: rng.uniform(-2e-3, 2e-3, 3).tolist() for _, m, _, _, _ in ELEMENTS}
    elements = []
    for name, marker, a, b, full in ELEMENTS:
        k = np.concatenate([_loguniform(rng, 1, 1e3, 3), _loguniform(rng, 1e-6, 1e-3, 3)])
        c = np.concatenate([_loguniform(rng, 1e-4, 1e-2, 3), _loguniform(rng, 1e-10, 1e-7, 3)])
        if full:  # non-symmetric, dimensionally consistent 6x6
            stiffness = (rng.normal(size=(6, 6)) * np.sqrt(np.outer(k, k))).tolist()
            damping = (rng.normal(size=(6, 6)) * np.sqrt(np.outer(c, c))).tolist()
        else:
            stiffness, damping = k.tolist(), c.tolist()
        elements.append(
            {"name": name, "marker": marker, "body_a": a, "body_b": b, "stiffness": stiffness, "damping": damping}
        )
    direction = [0.0, 1.0, 0.0] if seed % 2 == 0 else (lambda d: (d / np.linalg.norm(d)).tolist())(rng.normal(size=3))
    excitation = {
        "marker": "KH7",
        "body": "MIC",
        "direction": direction,
        "amplitude": float(_loguniform(rng, 1e-7, 1e-5)),
        "frequency": 1000.0,
    }
    return {"bodies": bodies, "markers": markers, "elements": elements, "excitation": excitation}


def _bodies(c_mic=(0.0, 0.0, 0.0), c_stapes=(0.0, 2e-3, 0.0)):
    return {
        "MIC": {
            "mass": 2e-6,
            "center_of_mass": list(c_mic),
            "inertia": [[5e-12, 1e-13, 0.0], [1e-13, 4e-12, 0.0], [0.0, 0.0, 6e-12]],
        },
        "stapes": {
            "mass": 5e-7,
            "center_of_mass": list(c_stapes),
            "inertia": [[3e-14, 0.0, 2e-15], [0.0, 2e-14, 0.0], [2e-15, 0.0, 4e-14]],
        },
    }


def _element(name, marker, a, b, stiffness, damping=None):
    return {
        "name": name,
        "marker": marker,
        "body_a": a,
        "body_b": b,
        "stiffness": stiffness,
        "damping": damping if damping is not None else [0.0] * 6,
    }


# Single spring: k_y between ground and MIC at P = c + (a, 0, 0); force F along +y at
# the umbo U = c + (b, 0, 0). The point P moves by y + gamma * a in y (theta x r with
# theta = gamma e_z, r = a e_x), so K = k [1 a; a a^2] on (y, gamma), D likewise, and
# h = F [1, b] on (y, gamma).
K_Y, C_Y, A_ARM, B_ARM, F_AMP = 200.0, 3e-3, 2e-3, 3e-3, 1e-6


def single_spring_input():
    return {
        "bodies": _bodies(),
        "markers": {"KH6": [A_ARM, 0.0, 0.0], "KH7": [B_ARM, 0.0, 0.0]},
        "elements": [
            _element(
                "lig_mallei_laterale",
                "KH6",
                "ground",
                "MIC",
                [0.0, K_Y, 0.0, 0.0, 0.0, 0.0],
                [0.0, C_Y, 0.0, 0.0, 0.0, 0.0],
            )
        ],
        "excitation": {
            "marker": "KH7",
            "body": "MIC",
            "direction": [0.0, 1.0, 0.0],
            "amplitude": F_AMP,
            "frequency": 1000.0,
        },
    }


def single_spring_expected():
    K = np.zeros((9, 9))
    y, g = IDX["y_MIC"], IDX["gamma_MIC"]
    K[y, y], K[y, g], K[g, y], K[g, g] = 1.0, A_ARM, A_ARM, A_ARM**2
    h = np.zeros(9)
    h[y], h[g] = F_AMP, F_AMP * B_ARM
    return {"K": K_Y * K, "D": C_Y * K, "h": h}


# Couplings, each hand-checked:
# * non-symmetric 6x6 at P = c_MIC, ground-MIC: Ke[x, beta] = k1 (force x from beta),
#   Ke[alpha, y] = k2 (moment alpha from y), Ce[z, gamma] = c1. With P at the centre of
#   gravity, e = q_MIC, so K[x, beta] = k1, K[alpha, y] = k2, D[z, gamma] = c1 and the
#   transposed entries are zero.
# * joint MIC-stapes at KAS = c_MIC (stapes offset (0, -d, 0)), k_y = kj: dr_y = y_s - y_M,
#   so K = kj [1 -1; -1 1] on (y_MIC, y_stapes).
# * annular ligament at KAR = c_S + (0, d, 0): k_x = kr_x, k_z = kr_z give, with
#   theta x r = (-gamma d, 0, alpha d), K[gamma_s, gamma_s] = kr_x d^2, K[alpha_s, alpha_s]
#   = kr_z d^2; its Ke[y, gamma] = kr_yg (non-symmetric) adds K[y_s, gamma_s] = kr_yg
#   (the y displacement of P does not depend on alpha, gamma here), K[gamma_s, y_s] = 0.
K1, K2, C1, KJ, KRX, KRZ, KRYG, D_ST = 7.0, 3e-4, 2e-5, 300.0, 40.0, 60.0, -0.2, 1e-3


def couplings_input():
    c_s = [0.0, 2e-3, 0.0]
    ke = np.zeros((6, 6))
    ke[0, 4], ke[3, 1] = K1, K2
    ce = np.zeros((6, 6))
    ce[2, 5] = C1
    kr = np.zeros((6, 6))
    kr[0, 0], kr[2, 2], kr[1, 5] = KRX, KRZ, KRYG
    return {
        "bodies": _bodies(c_stapes=c_s),
        "markers": {"KH7": [0.0, 0.0, 0.0], "KAS": [0.0, 0.0, 0.0], "KAR": [0.0, c_s[1] + D_ST, 0.0]},
        "elements": [
            _element("tympanic_membrane", "KH7", "ground", "MIC", ke.tolist(), ce.tolist()),
            _element("incudostapedial_joint", "KAS", "MIC", "stapes", [0.0, KJ, 0.0, 0.0, 0.0, 0.0]),
            _element("lig_annulare", "KAR", "ground", "stapes", kr.tolist(), np.zeros((6, 6)).tolist()),
        ],
        "excitation": {
            "marker": "KH7",
            "body": "MIC",
            "direction": [0.0, 1.0, 0.0],
            "amplitude": F_AMP,
            "frequency": 1000.0,
        },
    }


def couplings_expected():
    i = IDX
    K = np.zeros((9, 9))
    D = np.zeros((9, 9))
    K[i["x_MIC"], i["beta_MIC"]] = K1
    K[i["alpha_MIC"], i["y_MIC"]] = K2
    D[i["z_MIC"], i["gamma_MIC"]] = C1
    ym, ys = i["y_MIC"], i["y_stapes"]
    K[ym, ym] += KJ
    K[ys, ys] += KJ
    K[ym, ys] -= KJ
    K[ys, ym] -= KJ
    K[i["gamma_stapes"], i["gamma_stapes"]] += KRX * D_ST**2
    K[i["alpha_stapes"], i["alpha_stapes"]] += KRZ * D_ST**2
    K[i["y_stapes"], i["gamma_stapes"]] += KRYG
    h = np.zeros(9)
    h[i["y_MIC"]] = F_AMP
    return {"K": K, "D": D, "h": h}


def expected_mass(model_input):
    mic, sta = model_input["bodies"]["MIC"], model_input["bodies"]["stapes"]
    M = np.zeros((9, 9))
    M[0:3, 0:3] = mic["mass"] * np.eye(3)
    M[3:6, 3:6] = mic["inertia"]
    M[6, 6] = sta["mass"]
    Is = np.asarray(sta["inertia"])
    M[np.ix_([7, 8], [7, 8])] = Is[np.ix_([0, 2], [0, 2])]
    return M


# -- comparison with readable messages ----------------------------------------------------
def _label(index):
    return tuple(COORDS[i] for i in index) if len(index) == 2 else COORDS[index[0]]


def differences(key, got, want, rtol=RTOL, atol=0.0):
    """Entries that differ: both relative to the largest |entry| of ``want``
    and after balancing the units with SCALE (rotations as L_REF * angle, so that
    the rotational entries, some 1e-6 of the translational ones in SI, are checked
    as tightly as the rest)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    if got.shape != want.shape:
        return [f"{key}: shape {got.shape}, expected {want.shape}"]
    s = SCALE if want.ndim == 1 else np.outer(SCALE, SCALE)
    out = []
    for what, g, w in (("raw", got, want), ("unit-balanced", got * s, want * s)):
        tol = rtol * np.abs(w).max() + atol
        bad = np.argwhere(np.abs(g - w) > tol)
        for index in bad[:12]:
            index = tuple(index)
            out.append(f"{key}[{_label(index)}] ({what}): got {got[index]:.6e}, expected {want[index]:.6e}")
        if len(bad) > 12:
            out.append(f"{key}: ... {len(bad) - 12} more ({what})")
        if len(bad):
            break
    return out


def assert_model_equal(got, want, who, keys=("M", "D", "K", "h"), rtol=RTOL):
    problems = [p for key in keys for p in differences(key, got[key], want[key], rtol)]
    assert not problems, f"{who}:\n  " + "\n  ".join(problems)


# -- the oracle itself against the hand checks ---------------------------------------------
@pytest.fixture(scope="module")
def single_spring_oracle():
    return oracle.derive(single_spring_input())


@pytest.fixture(scope="module")
def couplings_oracle():
    return oracle.derive(couplings_input())


def test_oracle_single_spring_by_hand(single_spring_oracle):
    want = {**single_spring_expected(), "M": expected_mass(single_spring_input())}
    assert_model_equal(single_spring_oracle, want, "sympy oracle vs hand calculation (single spring)")


def test_oracle_couplings_by_hand(couplings_oracle):
    want = {**couplings_expected(), "M": expected_mass(couplings_input())}
    assert_model_equal(couplings_oracle, want, "sympy oracle vs hand calculation (couplings)")


def test_oracle_rotation_measure_is_first_order_irrelevant():
    # Kardan angles of the relative rotation and the skew part of the relative
    # direction cosine matrix differ at second order only. The linear model
    # reads the relative motion e of an element to first order (e(0) = 0, so
    # K = sum G^T Ke G with G = de/dq at 0): equal first derivatives of the two
    # measures, for every pair of frames an element joins, give equal models.
    # At a finite rotation of 0.01-0.02 rad the two differ by O(q^2), so the
    # check can tell the measures apart.
    at = 0.01 * (1 + np.random.default_rng(3).random(9))
    for body_a, body_b in (("ground", "MIC"), ("MIC", "stapes"), ("ground", "stapes")):
        kardan, kardan_at = oracle.rotation_measure_derivatives(body_a, body_b, "kardan", at)
        skew, skew_at = oracle.rotation_measure_derivatives(body_a, body_b, "skew", at)
        np.testing.assert_allclose(kardan, skew, rtol=0, atol=1e-15, err_msg=f"{body_a} -> {body_b}")
        assert np.abs(kardan).max() == 1.0  # a rotation coordinate moves the measure one to one
        gap = np.abs(kardan_at - skew_at).max()
        assert 1e-7 < gap < 10 * np.abs(at).max() ** 2, (body_a, body_b, gap)


# -- the pipeline -----------------------------------------------------------------------------
def test_assemble_single_spring_by_hand():
    model_input = single_spring_input()
    want = {**single_spring_expected(), "M": expected_mass(model_input)}
    assert_model_equal(
        assemble(model_input),
        want,
        "pipeline.dynamics.assembly.assemble vs hand calculation (single spring k_y at r = (a, 0, 0), "
        "force F e_y at (b, 0, 0): K = k[1 a; a a^2], h = F[1, b] on (y_MIC, gamma_MIC))",
    )


def test_assemble_couplings_by_hand():
    model_input = couplings_input()
    want = {**couplings_expected(), "M": expected_mass(model_input)}
    assert_model_equal(
        assemble(model_input),
        want,
        "pipeline.dynamics.assembly.assemble vs hand calculation (non-symmetric Ke used as given, "
        "not transposed; joint sign; stapes arms)",
    )


# The three random models (15-25 s each) in `make test-slow`; `make test` keeps the hand cases.
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_assemble_matches_sympy_derivation(seed):
    model_input = random_model_input(seed)
    want = oracle_for_seed(seed)
    got = assemble(model_input)
    assert len(got["coordinates"]) == 9 and len(set(got["coordinates"])) == 9
    problems = [p for key in ("M", "D", "K", "h") for p in differences(key, got[key], want[key])]
    if problems:
        # Triage: which side does docs/design.md's closed form K = sum G^T Ke G agree with?
        closed = oracle.small_motion_formula(model_input)
        side = {
            who: not any(differences(k, closed[k], m[k], 1e-9) for k in ("M", "D", "K", "h"))
            for who, m in (("sympy", want), ("pipeline", got))
        }
        problems.append(f"docs/design.md closed form agrees with: {[w for w, ok in side.items() if ok] or 'neither'}")
    assert not problems, f"pipeline.dynamics.assembly.assemble vs sympy derivation (seed {seed}):\n  " + "\n  ".join(
        problems
    )
