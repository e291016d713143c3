"""Planar 3-DOF swimmer dynamics: Eqs. 2.1-2.8 of the thesis.

State ``(x, y, theta, u, v, r)``: world position (m, y up), heading (rad, CCW from +x),
surge ``u`` along the body, sway ``v`` to the fish's left (m/s) and yaw rate ``r``
(rad/s, CCW positive).

Equations (``m_t = (m + m_add) x inertia_factor``, ``I_t = (Izz + I_add) x
rot_inertia_factor``)::

    m_t du/dt = T_i - 1/2 rho (C_Di A_i + C_Dfin A_fin) u|u|                 (2.1)
    m_t dv/dt = T_j - 1/2 rho C_Dj A_j v|v|                                  (2.2)
    I_t dr/dt = -T_j r_tail - F_rot1 r1 - F_rot2 r2 - F_t1 r_t1 + F_t2 r_t2  (2.3)
    F_rotk = 1/2 C_Dj rho A_pk (r_k r)|r_k r|                                (2.4, 2.5)
    F_tk   = 1/2 C_Dj rho A_pk v|v|                                          (2.6, 2.7)
    dx/dt = u cos(theta) - v sin(theta),  dy/dt = u sin(theta) + v cos(theta),  dtheta/dt = r

Assumptions the thesis leaves open (values chosen, and why):

- Drag opposes motion: ``v^2`` of the thesis is written ``v|v|``.
- Signs of the lateral moments: the thesis's Eq. 2.3 (``+T_j r_tail ... - F_t2 r_t2 +
  F_t1 r_t1``) is right for a ``j`` axis pointing to the fish's right. With ``j`` to the
  left (fishtrack's CCW frame) every lateral force changes sign, giving the line above.
  Physically: a thrust pushing the tail right turns the nose left, and sideways motion
  weathervanes the body (the tail, with more area, lags).
- ``r_tail`` = distance from the centre of mass to the tail tip, ``L - x_cm``: Lighthill's
  reactive thrust is shed at the trailing edge.
- Arms from Eq. 2.8 (centroid of the load): the nose segment is ``[0, x_cm]`` behind the
  head, the tail segment ``[x_cm, L]``, each with uniform presented width. The rotational
  drag load grows as ``u^2`` along the segment, so ``r_k = 3 l_k / 4``; the translational
  drag load is uniform, so ``r_tk = l_k / 2``. Default ``x_cm = L / 2``.
- Sway-yaw coupling: none, as in the thesis (``coupling='thesis'``). With
  ``coupling='rigid-body'`` the body-frame Coriolis terms are added:
  ``m_t (du/dt - v r) = X``, ``m_t (dv/dt + u r) = Y`` (equal added masses, so no Munk
  moment).
- C_Dj carries the sway factor in Eqs. 2.2, 2.6, 2.7 and the rotational factor in
  Eqs. 2.4, 2.5 (the thesis scaled C_Dj by 3 for all of them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from fishtrack.model.params import ModelParams
from fishtrack.model.thrust import thrust_components


@dataclass(frozen=True)
class MomentArms:
    """Moment arms about the centre of mass, m (Eq. 2.8)."""

    r_tail: float
    r1: float
    r2: float
    r_t1: float
    r_t2: float


def moment_arms(params: ModelParams) -> MomentArms:
    """Arms of Eq. 2.8 for uniform-width nose and tail segments (see module notes)."""
    l1 = params.cm_from_head
    l2 = params.length_m - l1
    return MomentArms(r_tail=l2, r1=0.75 * l1, r2=0.75 * l2, r_t1=0.5 * l1, r_t2=0.5 * l2)


class Dynamics:
    """Right-hand side of the equations of motion for fixed parameters.

    Parameters
    ----------
    params : ModelParams
    """

    def __init__(self, params: ModelParams):
        p = params
        self.params = p
        rho = p.water_density_kg_m3
        arms = moment_arms(p)
        self.arms = arms
        self.m_t = (p.mass_kg + p.added_mass_kg) * p.inertia_factor
        self.i_t = (p.izz_kg_m2 + p.added_izz_kg_m2) * p.rot_inertia_factor
        self.k_surge = 0.5 * rho * (p.cd_surge * p.surge_drag_factor * p.area_surge_m2
                                    + p.cd_fin * p.fin_area_m2)
        cdj_sway = p.cd_sway * p.sway_drag_factor
        cdj_rot = p.cd_sway * p.rot_drag_factor
        self.k_sway = 0.5 * rho * cdj_sway * p.area_sway_m2
        # yaw moment of Eqs. 2.4-2.5: -(k1 r1^3 + k2 r2^3) r|r|
        self.k_rot = 0.5 * rho * cdj_rot * (p.area_nose_m2 * arms.r1 ** 3 + p.area_tail_m2 * arms.r2 ** 3)
        # net moment of Eqs. 2.6-2.7: (A2 r_t2 - A1 r_t1) * 1/2 rho C_Dj v|v|
        self.k_trans = 0.5 * rho * cdj_sway * (p.area_tail_m2 * arms.r_t2 - p.area_nose_m2 * arms.r_t1)
        self.coupled = p.coupling == "rigid-body"

    def thrust(self, h_low_m: float, h_high_m: float, u_m_per_s: float) -> tuple[float, float]:
        """``(T_i, T_j)``, N, of a beat between two signed tail extremes at surge speed u."""
        if h_low_m == 0.0 and h_high_m == 0.0:
            return 0.0, 0.0
        return thrust_components(h_low_m, h_high_m, u_m_per_s, self.params)

    def rhs(self, state, h_low_m: float, h_high_m: float):
        """Time derivative of ``(x, y, theta, u, v, r)`` for a beat between ``h_low``, ``h_high``."""
        _, _, theta, u, v, r = state
        t_i, t_j = self.thrust(h_low_m, h_high_m, u)
        fx = t_i - self.k_surge * u * abs(u)
        fy = t_j - self.k_sway * v * abs(v)
        moment = (-t_j * self.arms.r_tail - self.k_rot * r * abs(r) + self.k_trans * v * abs(v))
        du = fx / self.m_t
        dv = fy / self.m_t
        if self.coupled:
            du += v * r
            dv -= u * r
        c, s = math.cos(theta), math.sin(theta)
        return (u * c - v * s, u * s + v * c, r, du, dv, moment / self.i_t)

    def steady_surge_speed(self, h_low_m: float, h_high_m: float) -> float:
        """Closed-form speed where thrust equals drag (Eq. 2.1 with du/dt = 0), m/s.

        Eq. 2.11 is ``T(U) = a - b U^2`` per half-stroke, so ``a - b U^2 = k_surge U^2``.
        """
        p = self.params
        omega = p.omega_rad_per_s
        k = 2 * math.pi / p.wavelength
        ml4 = math.pi * p.water_density_kg_m3 * p.tail_span ** 2 / 16
        a = b = 0.0
        for h in (h_low_m, h_high_m):
            cos_psi = math.cos(math.atan2(h, p.tail_length))
            a += 0.5 * cos_psi * ml4 * omega ** 2 * h * h
            b += 0.5 * cos_psi * ml4 * (k * k * h * h + (h / p.tail_length) ** 2)
        return math.sqrt(a / (b + self.k_surge))
