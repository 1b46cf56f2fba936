import math

import torch

from drinsgen.model import earth


def test_normal_gravity_matches_wgs84_equator_and_pole():
    g = earth.gravity(torch.tensor([0.0, math.pi / 2], dtype=torch.float64))
    assert abs(float(g[0]) - 9.7803253359) < 1e-9
    assert abs(float(g[1]) - 9.8321849378) < 1e-6  # WGS-84 polar normal gravity


def test_radii_of_curvature_at_equator_and_pole():
    r_m, r_n = earth.radii(torch.tensor([0.0, math.pi / 2], dtype=torch.float64))
    assert abs(float(r_n[0]) - earth.A) < 1e-6
    assert abs(float(r_m[0]) - earth.A * (1 - earth.E2)) < 1e-6
    assert abs(float(r_m[1]) - float(r_n[1])) < 1e-6  # the pole is umbilic


def test_schuler_period_is_84_4_minutes():
    for lat in (0.0, 0.49, 1.0):
        assert abs(earth.schuler_period_s(lat) / 60.0 - 84.4) / 84.4 < 0.005


def test_earth_rate_magnitude():
    w = earth.earth_rate_enu(torch.tensor(0.7, dtype=torch.float64))
    assert abs(float(w.norm()) - earth.OMEGA_IE) < 1e-18
    assert float(w[0]) == 0.0
