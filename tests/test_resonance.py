"""The driven resonance (pipeline.dynamics.response.driven_resonance) and the energy shares of a mode
(pipeline.dynamics.energy) against closed forms."""

import numpy as np
import pytest

from pipeline.dynamics import energy, response


@pytest.mark.parametrize("q_true", [0.7, 3.0, 15.0])
def test_a_single_oscillators_velocity_peak_and_q_are_exact(q_true):
    # m x'' + c x' + k x = F sin(w t): the velocity |i w / (k - w^2 m + i w c)| peaks at
    # w0 = sqrt(k/m) exactly and falls to 1/sqrt(2) of it where |k - w^2 m| = w c, i.e.
    # w = +-c/(2m) + sqrt(c^2/(4m^2) + k/m): the band is c/m wide, Q = sqrt(k m)/c exactly.
    m, k = 2.0e-5, 800.0
    c = np.sqrt(k * m) / q_true
    f = np.geomspace(100.0, 20000.0, 4000)
    w = 2 * np.pi * f
    velocity = np.abs(1j * w / (k - w**2 * m + 1j * w * c))
    found = response.driven_resonance(f, velocity)
    f0 = np.sqrt(k / m) / (2 * np.pi)
    root = np.sqrt(c**2 / (4 * m**2) + k / m)
    assert found["peak_hz"] == pytest.approx(f0, rel=2e-5)
    assert found["low_hz"] == pytest.approx((root - c / (2 * m)) / (2 * np.pi), rel=2e-4)
    assert found["high_hz"] == pytest.approx((root + c / (2 * m)) / (2 * np.pi), rel=2e-4)
    assert found["q"] == pytest.approx(q_true, rel=5e-4)  # grid of 4000 points: measured <= 1.3e-4


def test_a_response_rising_to_the_grid_edge_has_no_q():
    f = np.geomspace(100.0, 1000.0, 200)
    found = response.driven_resonance(f, f**2)
    assert found["at_edge"] and found["q"] is None and found["high_hz"] is None


def test_kinetic_shares_follow_the_blocks_of_m():
    # A shape that moves only the MIC's y and the stapes' alpha: the shares are the
    # two kinetic energies m_MIC |phi_y|^2 and I_xx |phi_alpha|^2 over their sum.
    M = np.diag([4.0, 4.0, 4.0, 1.0, 2.0, 3.0, 0.5, 0.25, 0.75])
    shape = np.zeros(9, complex)
    shape[1], shape[7] = 1.0, 2.0j
    shares = energy.kinetic_shares(shape, M)
    assert shares["MIC translation"] == pytest.approx(4.0 / (4.0 + 0.25 * 4))
    assert shares["stapes rocking"] == pytest.approx(1.0 / 5.0)
    assert shares["MIC rotation"] == 0 and shares["stapes piston"] == 0
    assert sum(shares.values()) == pytest.approx(1.0)


def test_strain_shares_of_two_springs_in_parallel():
    # The MIC translated along y by 1 between two springs k1 and k2 along y at two
    # markers: each stores k_i / 2, the shares are k_i / (k1 + k2).
    def element(name, marker, k, skew=0.0):
        stiffness = np.diag([0.0, k, 0.0, 0.0, 0.0, 0.0])
        stiffness[1, 3], stiffness[3, 1] = skew, -skew
        return {
            "name": name,
            "marker": marker,
            "body_a": "ground",
            "body_b": "MIC",
            "stiffness": stiffness.tolist(),
            "damping": [0.0] * 6,
        }

    model_input = {
        "bodies": {"MIC": {"center_of_mass": [0.0, 0.0, 0.0]}, "stapes": {"center_of_mass": [0.0, 1e-3, 0.0]}},
        "markers": {"A": [1e-3, 0.0, 0.0], "B": [-2e-3, 0.0, 0.0]},
        "elements": [element("one", "A", 100.0, skew=50.0), element("two", "B", 300.0)],
    }
    shape = np.zeros(9)
    shape[1] = 1.0
    shares = energy.strain_shares(shape, model_input)
    assert shares == pytest.approx({"one": 0.25, "two": 0.75})


def test_the_batched_peak_search_finds_each_oscillators_resonance():
    # Rows of single oscillators with f0 from 300 to 5000 Hz and Q from 1 to 15, on the uq
    # stage's 100-point grid: the parabola's vertex lands within 1 % of f0 (measured worst
    # 0.24 % at Q 15); a response rising to the grid's edge gives the edge.
    from pipeline.inference.batched import PEAK_HZ, PEAK_POINTS, peak_frequencies

    f = np.geomspace(*PEAK_HZ, PEAK_POINTS)
    w = 2 * np.pi * f
    f0 = np.array([300.0, 777.0, 2055.0, 5000.0])
    q = np.array([1.0, 3.0, 15.0, 6.0])
    m, k = 1e-5, (2 * np.pi * f0) ** 2 * 1e-5
    c = np.sqrt(k * m) / q
    velocity = np.abs(1j * w / (k[:, None] - w**2 * m + 1j * w * c[:, None]))
    found = peak_frequencies(f, np.vstack([velocity, f[None, :] ** 2]))
    np.testing.assert_allclose(found[:4], f0, rtol=1e-2)
    assert found[4] == f[-1]
