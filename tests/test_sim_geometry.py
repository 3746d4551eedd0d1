"""Planform integrals and wing mass against closed forms and docs/physics.md §1.7 / §2.3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import beta

from flapinv.sim.aero import AeroParams, QuasiSteadyModel
from flapinv.sim.geometry import Planform, wing_mass


def nondim(planform: Planform) -> dict[str, float]:
    """Ellington's non-dimensional moments from the integrals (no root offset)."""
    g = planform.integrals()
    r, cbar = planform.span, g.mean_chord
    return {
        "r1": g.int_xc / (g.area * r),
        "r2": math.sqrt(g.int_x2c / (g.area * r**2)),
        "r3": (g.int_x3c / (g.area * r**3)) ** (1 / 3),
        "c2": _int_c2(planform) / (cbar**2 * r),
        "rc2": g.int_xc2 / (cbar**2 * r**2),
        "c3": g.int_c3 / (cbar**3 * r),
        "c4": g.int_c4 / (cbar**4 * r),
    }


def _int_c2(planform: Planform) -> float:
    x, c, dx = planform.strips()
    return float(np.sum(c**2 * dx))


def test_half_ellipse_moments_match_beta_function_closed_forms() -> None:
    # ĉ(r̂) = (8/π)√(r̂(1 − r̂)) for a D-shaped wing of maximum chord at mid-span.
    pf = Planform("half-ellipse", span=0.070, chord_max=0.030, root_offset=0.0)
    m = nondim(pf)
    k = 8.0 / math.pi
    expected = {
        "r1": k * beta(2.5, 1.5),
        "r2": math.sqrt(k * beta(3.5, 1.5)),
        "r3": (k * beta(4.5, 1.5)) ** (1 / 3),
        "c2": k**2 / 6.0,
        "rc2": k**2 / 12.0,
        "c3": k**3 * beta(2.5, 2.5),
        "c4": k**4 / 30.0,
    }
    for key, value in expected.items():
        assert m[key] == pytest.approx(value, rel=1e-3), key
    # The table of docs/physics.md §1.7 (half-ellipse row), three decimals.
    table = {"r1": 0.500, "r2": 0.559, "r3": 0.603, "c2": 1.081, "rc2": 0.540, "c3": 1.216, "c4": 1.402}
    for key, value in table.items():
        assert m[key] == pytest.approx(value, abs=2e-3), key
    assert m["r3"] ** 3 / m["r2"] ** 2 == pytest.approx(0.700, abs=2e-3)
    assert pf.integrals().area == pytest.approx(math.pi / 4 * 0.070 * 0.030, rel=1e-3)


def test_quarter_ellipse_and_rectangle_moments() -> None:
    q = nondim(Planform("quarter-ellipse", root_offset=0.0))
    assert q["r1"] == pytest.approx(4.0 / (3.0 * math.pi), rel=1e-3)  # (4/π)∫r√(1−r²) = 4/(3π)
    assert q["r2"] == pytest.approx(0.5, rel=1e-3)  # (4/π)·π/16 = 1/4
    rect = nondim(Planform("rectangle", span=0.070, chord_max=0.030, root_offset=0.0))
    assert (rect["r1"], rect["r2"], rect["r3"]) == pytest.approx((0.5, 0.577, 0.630), abs=1e-3)


def test_root_offset_second_moment_matches_f2_formula() -> None:
    # F̂2 = r̂2² + 2x̂_r r̂1 + x̂_r² (docs/physics.md §1.2) for a rectangle r̂1 = 1/2, r̂2² = 1/3.
    span, chord, x_r = 0.18, 0.06, 0.055
    g = Planform("rectangle", span, chord, x_r).integrals()
    xh = x_r / span
    f2 = 1.0 / 3.0 + 2.0 * xh * 0.5 + xh**2
    assert g.int_x2c == pytest.approx(span**3 * chord * f2, rel=1e-6)
    assert g.int_x2c == pytest.approx(chord * ((x_r + span) ** 3 - x_r**3) / 3.0, rel=1e-6)


def test_air_wing_mass_and_added_inertia_match_physics_table() -> None:
    # docs/physics.md §2.3: Mylar 12.7 µm at 1390 kg/m³ → 29 mg, d_g = 12.7 mm below the LE,
    # I_yy = 6.6e-9 kg·m², S_y = 3.7e-7 kg·m, added pitch inertia in air 8.0e-9 kg·m².
    pf = Planform("half-ellipse", 0.070, 0.030, 0.0, 0.0)
    m = wing_mass(pf, 12.7e-6 * 1390.0, rod_mass=0.0)
    assert float(m.mass) == pytest.approx(29e-6, rel=0.03)
    assert float(m.my / m.mass) == pytest.approx(12.7e-3, rel=0.03)
    assert float(m.j_span) == pytest.approx(6.6e-9, rel=0.03)
    assert float(m.my) == pytest.approx(3.7e-7, rel=0.03)
    model = QuasiSteadyModel(AeroParams(rho=1.20, c_rot=2.36), pf.integrals())
    assert float(model.am_xx) == pytest.approx(8.0e-9, rel=0.03)


def test_rod_adds_only_spanwise_moments() -> None:
    pf = Planform("rectangle", 0.1, 0.02, 0.01)
    bare = wing_mass(pf, 0.02, 0.0)
    rod = wing_mass(pf, 0.02, 1e-4)
    assert float(rod.mass - bare.mass) == pytest.approx(1e-4)
    assert float(rod.mx - bare.mx) == pytest.approx(1e-4 * (0.01 + 0.05))
    assert float(rod.j_chord - bare.j_chord) == pytest.approx(1e-4 * (0.11**3 - 0.01**3) / (3 * 0.1))
    assert float(rod.j_span) == float(bare.j_span) and float(rod.my) == float(bare.my)


def test_invalid_planform_is_rejected() -> None:
    with pytest.raises(ValueError, match="planform shape"):
        Planform("triangle")
    with pytest.raises(ValueError, match="pitch_axis"):
        Planform(pitch_axis=1.5)
