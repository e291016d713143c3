"""Swimming bias: Eq. 2.17 and Figure 2.5, with the prototype's saturation.

The actuator moment oscillates between a "low" moment ``M_a`` and a "high" moment
``M_b``; ``B = M_a / max(M) + M_b / max(M)`` (Eq. 2.17). A symmetric beat
(``M_a = -M_b = -max M``) is B = 0; B = 1 swings the tail from neutral to full on the high
side (``M_a = 0``, ``M_b = max M``). Positive bias turns counter-clockwise (Sec. 3.2.2),
so "high" is the fish's left.

The mapping used (`bias_to_moments`) shifts both extremes by ``B max(M)`` and clips them
at ``+/- max(M)``; it satisfies Eq. 2.17 exactly for ``|B| <= 2``. It is the same mapping
as Appendix C's firmware (``ACTSIGNAL = 500 BIAS``, duties 0..1000, neutral 500), whose
duty clamps (low duty <= 700, high duty >= 300) saturate the bias at ``|B| = 1.4``.
"""
from __future__ import annotations

from fishtrack.errors import ModelError
from fishtrack.model.params import ModelParams
from fishtrack.model.thrust import full_deflection_m

DUTY_NEUTRAL = 500.0
DUTY_FULL = 1000.0


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def saturate_bias(bias: float, max_bias: float = 1.4) -> float:
    """Clip the bias to ``[-max_bias, max_bias]`` (1.4: the Appendix C duty clamps)."""
    if bias != bias:
        raise ModelError(f"bias must be a number, but got {bias!r}")
    return _clip(float(bias), -max_bias, max_bias)


def bias_to_moments(bias: float, max_moment_n_m: float = 1.0, *, max_bias: float = 1.4) -> tuple[float, float]:
    """Low and high actuator moments ``(M_a, M_b)`` for a bias (Eq. 2.17, Fig. 2.5).

    ``M_a = clip(B - 1, -1, 1) max(M)``, ``M_b = clip(B + 1, -1, 1) max(M)`` after
    saturating B at ``max_bias``.
    """
    b = saturate_bias(bias, max_bias)
    return (_clip(b - 1.0, -1.0, 1.0) * max_moment_n_m, _clip(b + 1.0, -1.0, 1.0) * max_moment_n_m)


def moments_to_bias(m_low_n_m: float, m_high_n_m: float, max_moment_n_m: float = 1.0) -> float:
    """Eq. 2.17: ``B = M_a / max(M) + M_b / max(M)``."""
    return (m_low_n_m + m_high_n_m) / max_moment_n_m


def duties_to_bias(duty_low: float, duty_high: float) -> float:
    """Eq. 2.17 from Appendix C's servo duties (0..1000, neutral 500 = zero moment)."""
    return ((duty_low - DUTY_NEUTRAL) + (duty_high - DUTY_NEUTRAL)) / DUTY_NEUTRAL


def bias_to_deflections(bias: float, params: ModelParams) -> tuple[float, float]:
    """Signed tail extremes ``(h_low, h_high)``, m, for a bias (positive to the left).

    Eq. 2.9 is linear in M, so ``h = deflection_factor x H(max M) x M / max(M)``. The
    bias is saturated at ``params.max_bias`` and then divided by
    ``params.full_swing_bias`` (1 by Eq. 2.17; 1.4 reproduces Ch. 6's prototype, whose
    tail swings from neutral to full only at B = 1.4).
    """
    b = saturate_bias(bias, params.max_bias) / params.full_swing_bias
    m_low, m_high = bias_to_moments(b, 1.0, max_bias=2.0)
    h_full = full_deflection_m(params)
    return m_low * h_full, m_high * h_full


def measured_to_deflections(h1_m: float, h2_m: float) -> tuple[float, float]:
    """Table 5.1's measured magnitudes to signed extremes: ``(-H1, +H2)``.

    H1 is the excursion to the fish's right (the "low" side), H2 to its left. A negative
    H1 means the low extreme is itself left of the midline.
    """
    for name, value in (("h1_m", h1_m), ("h2_m", h2_m)):
        if value is None or value != value:
            raise ModelError(f"tail deflection {name} must be a number, but got {value!r}")
    return -float(h1_m), float(h2_m)
