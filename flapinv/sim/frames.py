"""Wing orientation from the three Euler angles, and the wing's body rates and accelerations.

World frame: Z up; the stroke axis is Z. Angles (rad): stroke φ about +Z; elevation θ lifts
the span out of the stroke plane (θ > 0 = tip up); pitch ψ turns the chord about the span.
Unit vectors: span e_s = (cosθ cosφ, cosθ sinφ, sinθ); stroke tangent e_t = (−sinφ, cosφ, 0);
e_u = e_s × e_t. Chord (leading → trailing edge) e_c = −cosψ·e_u − sinψ·e_t, so at ψ = 0 the
chord hangs perpendicular to the stroke plane (angle of attack 90°) and ψ > 0 tilts the
trailing edge back when φ increases (leading edge first). Wing normal e_n = e_s × e_c.

Body frame: x = e_s, y = e_c, z = e_n (right-handed). The angular velocity is
ω = φ̇·e_Z − θ̇·e_t − ψ̇·e_s, whose body components are returned by :func:`body_rates`; tests
check them against (RᵀṘ)^∨ of :func:`wing_axes` by finite differences.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def wing_axes(phi: Array, theta: Array, psi: Array) -> tuple[Array, Array, Array]:
    """World components of the body axes e_s, e_c, e_n, each of shape ``phi.shape + (3,)``."""
    sf, cf = np.sin(phi), np.cos(phi)
    st, ct = np.sin(theta), np.cos(theta)
    sp, cp = np.sin(psi), np.cos(psi)
    e_s = np.stack([ct * cf, ct * sf, st], axis=-1)
    e_c = np.stack([cp * st * cf + sp * sf, cp * st * sf - sp * cf, -cp * ct], axis=-1)
    e_n = np.stack([sp * st * cf - cp * sf, cp * cf + sp * st * sf, -sp * ct], axis=-1)
    return e_s, e_c, e_n


def body_rates(phi_d: Array, theta: Array, theta_d: Array, psi: Array, psi_d: Array) -> tuple[Array, Array, Array]:
    """Body components (ω_x, ω_y, ω_z) of the angular velocity (rad/s)."""
    st, ct = np.sin(theta), np.cos(theta)
    sp, cp = np.sin(psi), np.cos(psi)
    wx = phi_d * st - psi_d
    wy = theta_d * sp - phi_d * ct * cp
    wz = -(phi_d * ct * sp + theta_d * cp)
    return wx, wy, wz


def body_accelerations(
    phi_d: Array,
    phi_dd: Array,
    theta: Array,
    theta_d: Array,
    theta_dd: Array,
    psi: Array,
    psi_d: Array,
    psi_dd: Array,
) -> tuple[Array, Array, Array]:
    """Body components of dω/dt (rad/s²); the body frame rotates, but ω̇ is the same in both."""
    st, ct = np.sin(theta), np.cos(theta)
    sp, cp = np.sin(psi), np.cos(psi)
    wxd = st * phi_dd - psi_dd + ct * theta_d * phi_d
    wyd = -ct * cp * phi_dd + sp * theta_dd + phi_d * (st * cp * theta_d + ct * sp * psi_d) + cp * psi_d * theta_d
    wzd = -ct * sp * phi_dd - cp * theta_dd + phi_d * (st * sp * theta_d - ct * cp * psi_d) + sp * psi_d * theta_d
    return wxd, wyd, wzd


def to_world(e_s: Array, e_c: Array, e_n: Array, v_s: Array, v_c: Array, v_n: Array) -> Array:
    """World vector (last axis 3) from body components (v_s, v_c, v_n)."""
    return e_s * v_s[..., None] + e_c * v_c[..., None] + e_n * v_n[..., None]
