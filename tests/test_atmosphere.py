"""ISA values against the published ICAO standard-atmosphere table; airspeed conversions (A4)/(A5)."""

import numpy as np
import pytest

from uavfdd import atmosphere as atm

# (geopotential altitude m, T K, p Pa, rho kg/m³) from the ICAO/ISO 2533 table
TABLE = [
    (0.0, 288.15, 101325.0, 1.2250),
    (1000.0, 281.65, 89874.6, 1.1116),
    (5000.0, 255.65, 54019.9, 0.73612),
    (11000.0, 216.65, 22632.1, 0.36392),
    (15000.0, 216.65, 12044.6, 0.19367),
    (20000.0, 216.65, 5474.89, 0.088035),
    (25000.0, 221.65, 2511.0, 0.039466),
]


@pytest.mark.parametrize(("h", "t", "p", "rho"), TABLE)
def test_isa_table(h, t, p, rho):
    s = atm.isa(h)
    assert s.temperature == pytest.approx(t, abs=1e-9)
    assert s.pressure == pytest.approx(p, rel=2e-5)  # table quoted to 5-6 significant digits
    assert s.density == pytest.approx(rho, rel=1e-4)


def test_sea_level_density_constant():
    assert atm.RHO0 == pytest.approx(1.2250, abs=5e-5)


def test_vectorised_and_inverse():
    h = np.linspace(-500.0, 31000.0, 200)
    p = atm.isa_pressure(h)
    assert np.all(np.diff(p) < 0)
    np.testing.assert_allclose(atm.pressure_altitude(p), h, atol=1e-6)


def test_eas_tas_isa_tables():
    # at 5000 m ISA: sqrt(rho0/rho) = sqrt(1.2250/0.73612) = 1.29003
    p, t, _ = atm.isa(5000.0)
    assert atm.eas_to_tas(50.0, p, t) == pytest.approx(50.0 * 1.29003, rel=1e-4)
    assert atm.tas_to_eas(atm.eas_to_tas(50.0, p, t), p, t) == pytest.approx(50.0, rel=1e-12)
    # sea level: EAS == TAS
    assert atm.eas_to_tas(30.0, atm.P0, atm.T0) == pytest.approx(30.0, rel=1e-12)
    # 11 km: sqrt(1.2250/0.36392) = 1.83470
    p, t, _ = atm.isa(11000.0)
    assert atm.eas_to_tas(100.0, p, t) == pytest.approx(183.470, rel=1e-4)


def test_eas_from_dynamic_pressure():
    v = 40.0
    q = 0.5 * atm.RHO0 * v * v
    assert atm.eas_from_dynamic_pressure(q) == pytest.approx(v, rel=1e-12)
    assert atm.eas_from_dynamic_pressure(-3.0) == 0.0
    assert atm.eas_from_dynamic_pressure(100.0, ratio=1.9936) == pytest.approx(np.sqrt(199.36), rel=1e-12)


def test_geopotential():
    assert atm.geopotential_altitude(0.0) == 0.0
    assert atm.geopotential_altitude(10000.0) == pytest.approx(9984.3, abs=0.1)
