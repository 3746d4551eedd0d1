"""Wing axes and body rates: analytic formulas against (RᵀṘ)^∨ by finite differences."""

from __future__ import annotations

import numpy as np

from flapinv.sim.frames import body_accelerations, body_rates, wing_axes


def angles(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """A smooth three-angle motion and its exact first and second derivatives."""
    phi = 0.9 * np.sin(3.0 * t) + 0.2
    th = 0.4 * np.sin(5.0 * t + 1.0)
    ps = 1.1 * np.cos(2.0 * t) - 0.3
    d = (2.7 * np.cos(3.0 * t), 2.0 * np.cos(5.0 * t + 1.0), -2.2 * np.sin(2.0 * t))
    dd = (-8.1 * np.sin(3.0 * t), -10.0 * np.sin(5.0 * t + 1.0), -4.4 * np.cos(2.0 * t))
    return phi, th, ps, d, dd


def rotation(phi, th, ps) -> np.ndarray:
    e_s, e_c, e_n = wing_axes(phi, th, ps)
    return np.stack([e_s, e_c, e_n], axis=-1)  # columns = body axes in world coordinates


def test_axes_are_right_handed_and_hang_at_zero_pitch() -> None:
    t = np.linspace(0, 3, 50)
    phi, th, ps, _, _ = angles(t)
    r = rotation(phi, th, ps)
    assert np.allclose(np.einsum("tji,tjk->tik", r, r), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0)
    e_s, e_c, e_n = wing_axes(np.array(0.0), np.array(0.0), np.array(0.0))
    assert np.allclose(e_s, [1, 0, 0]) and np.allclose(e_c, [0, 0, -1]) and np.allclose(e_n, [0, 1, 0])
    # ψ > 0 tilts the trailing edge back against the stroke direction e_t = (0, 1, 0) at φ = 0.
    _, e_c, _ = wing_axes(np.array(0.0), np.array(0.0), np.array(0.3))
    assert e_c[1] < 0


def test_body_rates_match_numerical_rotation_derivative() -> None:
    t = np.linspace(0.1, 2.9, 41)
    h = 1e-6
    rp = rotation(*angles(t + h)[:3])
    rm = rotation(*angles(t - h)[:3])
    r0 = rotation(*angles(t)[:3])
    w_hat = np.einsum("tji,tjk->tik", r0, (rp - rm) / (2 * h))  # Rᵀ Ṙ
    numeric = np.stack([w_hat[:, 2, 1], w_hat[:, 0, 2], w_hat[:, 1, 0]], axis=-1)
    phi, th, ps, d, _ = angles(t)
    analytic = np.stack(body_rates(d[0], th, d[1], ps, d[2]), axis=-1)
    assert np.allclose(analytic, numeric, atol=1e-7)


def test_body_accelerations_match_derivative_of_rates() -> None:
    t = np.linspace(0.1, 2.9, 41)
    h = 1e-5

    def rates(tt):
        phi, th, ps, d, _ = angles(tt)
        return np.stack(body_rates(d[0], th, d[1], ps, d[2]), axis=-1)

    numeric = (rates(t + h) - rates(t - h)) / (2 * h)
    phi, th, ps, d, dd = angles(t)
    analytic = np.stack(body_accelerations(d[0], dd[0], th, d[1], dd[1], ps, d[2], dd[2]), axis=-1)
    assert np.allclose(analytic, numeric, atol=1e-6)
