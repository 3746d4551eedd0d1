"""Wing planform and mass: strip discretisation and the integrals the quasi-steady model needs.

Coordinates (body frame of ``flapinv.sim.frames``): ``x`` runs along the span from the pivot
on the stroke axis (the membrane covers ``root_offset <= x <= root_offset + span``); ``y``
runs along the chord from the pitch axis, positive toward the trailing edge, so the leading
edge is at ``y = -x0·c`` and the trailing edge at ``y = (1 - x0)·c`` (``x0`` = pitch-axis
position in chords from the leading edge). All lengths in metres.

Because the pitch axis passes through the pivot, every strip sees the same angle of attack
and a speed proportional to ``x`` (see ``flapinv.sim.aero``), so the blade-element sums reduce
to the span integrals below; they are computed once by the midpoint rule over many strips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANFORMS: tuple[str, ...] = ("half-ellipse", "quarter-ellipse", "rectangle")


@dataclass(frozen=True)
class PlanformIntegrals:
    """Span integrals of a planform about the pivot (x measured from the stroke axis).

    Units: ``int_xkcm`` = ∫ x^k c^m dx in m^(k+m+1). ``radius_2`` = √(∫x²c/∫c) (m) is the
    radius of the second moment of area, used as the reference radius for Wagner time.
    """

    span: float
    root_offset: float
    pitch_axis: float
    mean_chord: float
    int_c: float
    int_xc: float
    int_x2c: float
    int_x3c: float
    int_xc2: float
    int_x2c2: float
    int_c3: float
    int_xc3: float
    int_c4: float

    @property
    def area(self) -> float:
        """Wing area S (m²)."""
        return self.int_c

    @property
    def radius_2(self) -> float:
        """Radius of the second moment of area about the stroke axis (m)."""
        return float(np.sqrt(self.int_x2c / self.int_c))


@dataclass(frozen=True)
class Planform:
    """A flat wing with a straight leading edge (the pitch axis is parallel to it).

    Fields: ``shape`` one of ``PLANFORMS`` ("half-ellipse": D-shape with the maximum chord at
    mid-span; "quarter-ellipse": maximum chord at the root; "rectangle"); ``span`` R (m, root
    to tip of the membrane); ``chord_max`` (m); ``root_offset`` x_r (m, stroke axis to wing
    root); ``pitch_axis`` x̂0 (chords from the leading edge, 0 = leading edge); ``n_strips``
    (number of spanwise strips for the quadrature; cost is paid once, not per time step).
    """

    shape: str = "half-ellipse"
    span: float = 0.070
    chord_max: float = 0.030
    root_offset: float = 0.005
    pitch_axis: float = 0.0
    n_strips: int = 400

    def __post_init__(self) -> None:
        if self.shape not in PLANFORMS:
            raise ValueError(f"planform shape {self.shape!r} unknown; choose one of {PLANFORMS}")
        if not (self.span > 0 and self.chord_max > 0 and self.root_offset >= 0):
            raise ValueError("planform needs span > 0, chord_max > 0 and root_offset >= 0")
        if not 0.0 <= self.pitch_axis <= 1.0:
            raise ValueError(f"pitch_axis={self.pitch_axis} must lie in [0, 1] chords from the LE")
        if self.n_strips < 4:
            raise ValueError("n_strips must be at least 4")

    def chord(self, r_hat: np.ndarray) -> np.ndarray:
        """Chord (m) at non-dimensional span position ``r_hat`` ∈ [0, 1] from the root."""
        r = np.clip(np.asarray(r_hat, dtype=np.float64), 0.0, 1.0)
        if self.shape == "half-ellipse":
            return self.chord_max * np.sqrt(np.clip(1.0 - (2.0 * r - 1.0) ** 2, 0.0, None))
        if self.shape == "quarter-ellipse":
            return self.chord_max * np.sqrt(np.clip(1.0 - r**2, 0.0, None))
        return np.full_like(r, self.chord_max)

    def strips(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Midpoint strips: distance from the stroke axis ``x``, chord ``c`` and width ``dx`` (m)."""
        n = self.n_strips
        r_hat = (np.arange(n) + 0.5) / n
        dx = np.full(n, self.span / n)
        return self.root_offset + r_hat * self.span, self.chord(r_hat), dx

    def integrals(self) -> PlanformIntegrals:
        """The span integrals of this planform (see :class:`PlanformIntegrals`)."""
        x, c, dx = self.strips()

        def integral(k: int, m: int) -> float:
            return float(np.sum(x**k * c**m * dx))

        area = integral(0, 1)
        return PlanformIntegrals(
            span=self.span,
            root_offset=self.root_offset,
            pitch_axis=self.pitch_axis,
            mean_chord=area / self.span,
            int_c=area,
            int_xc=integral(1, 1),
            int_x2c=integral(2, 1),
            int_x3c=integral(3, 1),
            int_xc2=integral(1, 2),
            int_x2c2=integral(2, 2),
            int_c3=integral(0, 3),
            int_xc3=integral(1, 3),
            int_c4=integral(0, 4),
        )


@dataclass(frozen=True)
class MassProperties:
    """Mass moments of a flat wing about the pivot, in body axes (x span, y chord).

    ``mass`` (kg); ``mx`` = ∫x dm, ``my`` = ∫y dm (kg·m); ``j_span`` = ∫y² dm (inertia about
    the span/pitch axis), ``j_chord`` = ∫x² dm (about the chord axis), ``p_xy`` = ∫xy dm
    (kg·m²). The inertia tensor about the pivot is [[j_span, −p_xy, 0], [−p_xy, j_chord, 0],
    [0, 0, j_span + j_chord]]. Fields may be arrays (one value per event).
    """

    mass: np.ndarray | float
    mx: np.ndarray | float
    my: np.ndarray | float
    j_span: np.ndarray | float
    j_chord: np.ndarray | float
    p_xy: np.ndarray | float


def wing_mass(
    planform: Planform,
    areal_density: float,
    rod_mass: np.ndarray | float = 0.0,
) -> MassProperties:
    """Mass moments of a uniform membrane (``areal_density`` kg/m²) plus a thin leading-edge
    rod of mass ``rod_mass`` (kg) lying on the pitch axis over the membrane's span.

    Why: the passive hinges respond to these inertias, and the load cells feel the wing's
    inertial reaction (docs/physics.md §2.2–2.3).
    """
    x, c, dx = planform.strips()
    x0 = planform.pitch_axis
    sigma = areal_density
    first_y = ((1.0 - x0) ** 2 - x0**2) * c**2 / 2.0
    second_y = ((1.0 - x0) ** 3 + x0**3) * c**3 / 3.0
    m_mem = sigma * np.sum(c * dx)
    x_r, span = planform.root_offset, planform.span
    rod = np.asarray(rod_mass, dtype=np.float64)
    rod_x = x_r + span / 2.0
    rod_x2 = ((x_r + span) ** 3 - x_r**3) / (3.0 * span)
    return MassProperties(
        mass=m_mem + rod,
        mx=sigma * np.sum(x * c * dx) + rod * rod_x,
        my=sigma * np.sum(first_y * dx) + 0.0 * rod,
        j_span=sigma * np.sum(second_y * dx) + 0.0 * rod,
        j_chord=sigma * np.sum(x**2 * c * dx) + rod * rod_x2,
        p_xy=sigma * np.sum(x * first_y * dx) + 0.0 * rod,
    )
