"""Tail deflection and mean thrust: Eqs. 2.9-2.16 of the thesis.

Sign conventions (fishtrack world frame, counter-clockwise angles): the body frame has
``i`` forward and ``j`` to the fish's **left**. A signed tail excursion ``h`` is positive
to the left. In a beat the tail swings between two extremes ``h_low`` (the "low" actuator
position, to the right for a symmetric beat) and ``h_high`` (to the left). Measured
deflections as in Table 5.1 are magnitudes: ``H1`` to the right and ``H2`` to the left,
so ``h_low = -H1`` and ``h_high = +H2``.

The thrust split (Eqs. 2.13-2.15) is done per half-stroke: the stroke to each extreme
``h`` produces Lighthill's mean thrust of a beat of amplitude ``|h|`` (Eq. 2.11) for half
of the cycle, directed along the tail, whose angle is ``psi = atan(h / (L - a))``
(Eq. 2.15). A tail offset to the left points its thrust forward and to the right, which
pushes the tail right and turns the nose left (counter-clockwise).
"""
from __future__ import annotations

import math

from fishtrack.model.params import ModelParams


def tail_deflection_eq29(moment_n_m: float, params: ModelParams) -> tuple[float, float]:
    """Slender-body tail deflection and phase for an actuator moment (Eqs. 2.9, 2.10).

    Parameters
    ----------
    moment_n_m : float
        Applied moment M, N m (its sign is the side; the magnitude is used).
    params : ModelParams

    Returns
    -------
    deflection_m : float
        Raw H of Eq. 2.9, m, *without* `params.deflection_factor` (the thesis found it
        over-predicts by ~5; multiply by the factor, 0.2 by default, Ch. 6).
    phase_rad : float
        Eq. 2.10, taken with ``atan2`` so that above resonance it exceeds pi/2.
    """
    ell = params.tail_length
    omega = params.omega_rad_per_s
    stiffness = params.tail_modulus_pa * params.tail_second_moment_m4 / ell ** 4
    inertia = (params.tail_density_kg_m3 * params.tail_section_area_m2
               + params.tail_mass_per_length_kg_m) * omega ** 2
    damping = params.tail_viscosity_pa_s * params.tail_second_moment_m4 * omega / ell ** 4
    k_dyn = stiffness - inertia
    deflection = (abs(moment_n_m) / ell ** 2) / math.hypot(k_dyn, damping)
    return deflection, math.atan2(damping, k_dyn)


def full_deflection_m(params: ModelParams) -> float:
    """Corrected tail deflection at the full moment: ``deflection_factor x H(max M)``, m."""
    return params.deflection_factor * tail_deflection_eq29(params.max_moment_n_m, params)[0]


def tail_added_mass_kg_per_m(params: ModelParams) -> float:
    """Added mass per unit length at the tail, Eq. 2.12: ``m(L) = pi rho s(L)^2 / 4``, kg/m."""
    return math.pi * params.water_density_kg_m3 * params.tail_span ** 2 / 4


def lighthill_thrust_n(amplitude_m: float, speed_m_per_s: float, params: ModelParams) -> float:
    """Lighthill's mean thrust of a tail beat of amplitude H(L), Eq. 2.11, N.

    ``<T> = m(L)/4 (omega^2 H^2 (1 - U^2 k^2 / omega^2) - U^2 H'(L)^2)`` with
    ``k = 2 pi / wavelength`` and the tail slope ``H'(L) = H / (L - a)`` (the tail angle of
    Eq. 2.15). At rest (U = 0) it is ``m(L) omega^2 H^2 / 4``.
    """
    omega = params.omega_rad_per_s
    k = 2 * math.pi / params.wavelength
    slope = amplitude_m / params.tail_length
    u2 = speed_m_per_s * speed_m_per_s
    return tail_added_mass_kg_per_m(params) / 4 * (
        omega ** 2 * amplitude_m ** 2 * (1 - u2 * k * k / omega ** 2) - u2 * slope ** 2)


def thrust_components(h_low_m: float, h_high_m: float, speed_m_per_s: float,
                      params: ModelParams) -> tuple[float, float]:
    """Mean thrust along and across the body for a beat between two extremes (Eqs. 2.11-2.15).

    Parameters
    ----------
    h_low_m, h_high_m : float
        Signed tail extremes, m, positive to the fish's left (``-H1`` and ``+H2``).
    speed_m_per_s : float
        Surge speed U of Eq. 2.11.

    Returns
    -------
    thrust_i_n, thrust_j_n : float
        Forward thrust and lateral thrust (positive to the left), N: each half-stroke
        contributes half of ``T(|h|)`` at angle ``psi = atan(h / (L - a))``:
        ``T_i = sum T cos psi / 2`` (Eq. 2.13), ``T_j = -sum T sin psi / 2`` (Eq. 2.14).
    """
    thrust_i = thrust_j = 0.0
    for h in (h_low_m, h_high_m):
        t = lighthill_thrust_n(h, speed_m_per_s, params)
        psi = math.atan2(h, params.tail_length)
        thrust_i += 0.5 * t * math.cos(psi)
        thrust_j -= 0.5 * t * math.sin(psi)
    return thrust_i, thrust_j


def reynolds_number(speed_m_per_s: float, length_m: float, *, density_kg_m3: float = 1000.0,
                    viscosity_pa_s: float = 1.0e-3) -> float:
    """Eq. 2.16: ``Re = rho U D / mu``.

    With the thesis's own inputs (U = 0.127 m/s, D = 0.254 m, water) this is about
    32,000, not the 3600 quoted in Sec. 2.4 (which would need U ~ 0.014 m/s).
    """
    return density_kg_m3 * speed_m_per_s * length_m / viscosity_pa_s
