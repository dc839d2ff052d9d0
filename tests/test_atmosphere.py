"""US Standard Atmosphere 1976 (geopotential altitude): the heights rlhab places pressure levels at."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlhab.winds.atmosphere import G0_MPS2, R_AIR, altitude_km, pressure_pa, temperature_k


@pytest.mark.parametrize(
    "p_hpa, h_km",
    # docs/winds.md, 'ERA5 pressure levels': the levels that bracket the 15-25 km band
    [(150, 13.6), (125, 14.8), (100, 16.2), (70, 18.4), (50, 20.6), (30, 23.8), (20, 26.5)],
)
def test_era5_levels_sit_at_their_standard_heights(p_hpa, h_km):
    assert altitude_km(p_hpa * 100.0) == pytest.approx(h_km, abs=0.05)


@pytest.mark.parametrize("h_km, p_pa", [(0.0, 101325.0), (11.0, 22632.06), (20.0, 5474.889), (32.0, 868.0187)])
def test_layer_bases_have_the_tabulated_pressures(h_km, p_pa):
    assert pressure_pa(h_km) == pytest.approx(p_pa, rel=1e-6)


def test_isothermal_layer_by_hand():
    # 11-20 km: T = 216.65 K, p = p11 exp(-g0 (h - 11 km) / (R T)); at 16 km:
    expected = 22632.06 * math.exp(-G0_MPS2 * 5000.0 / (R_AIR * 216.65))
    assert expected == pytest.approx(10287.5, abs=1.0)
    assert pressure_pa(16.0) == pytest.approx(expected, rel=1e-9)


def test_gradient_layer_by_hand():
    # 20-32 km: T = 216.65 + 1.0 K/km (h - 20), p = p20 (T20 / T)^(g0 / (R L)); at 25 km:
    expected = 5474.889 * (216.65 / 221.65) ** (G0_MPS2 / (R_AIR * 0.001))
    assert pressure_pa(25.0) == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(2511.0, abs=1.0)


def test_temperatures():
    np.testing.assert_allclose(temperature_k([0.0, 11.0, 15.0, 20.0, 25.0, 32.0]), [288.15, 216.65, 216.65, 216.65, 221.65, 228.65])


def test_pressure_is_continuous_and_decreasing_and_inverts():
    h = np.linspace(0.0, 70.0, 7001)
    p = pressure_pa(h)
    assert np.all(np.diff(p) < 0)
    assert np.max(np.abs(np.diff(np.log(p)))) < 2e-3  # no jumps at layer boundaries
    np.testing.assert_allclose(altitude_km(p), h, atol=1e-9)


def test_batched_shapes_are_kept():
    h = np.full((2, 3), 18.0)
    assert pressure_pa(h).shape == (2, 3) and altitude_km(pressure_pa(h)).shape == (2, 3)
