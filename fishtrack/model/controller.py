"""Compass heading control: Eq. 3.1, the bias law, Eq. 4.1, and Appendix C's firmware.

Two angle conventions meet here; every function says which it takes:

- **world**: fishtrack's frame, degrees counter-clockwise from +x;
- **compass**: the Devantech CMPS03's reading, degrees *clockwise* from magnetic north,
  in [0, 360).

``compass = (north_world - world) mod 360`` where ``north_world`` is the world direction
of magnetic north (`ModelParams.compass_north_deg`, default 90: north along +y).

The bias law. The thesis writes ``B = -K_c e`` with ``e = theta_ref - theta_meas`` in
compass angles, which grow clockwise (Sec. 3.2.2); in the CCW world frame the same law is
``B = +K_c e``. ``K_c = 1 / max(theta_ext)`` = 5.729 per radian for 10 degrees (Eq. 6.1),
the firmware's ``KP = 1/10`` per degree.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from fishtrack.errors import ModelError
from fishtrack.model.bias import DUTY_FULL, DUTY_NEUTRAL, duties_to_bias

KC_PER_RAD = 1.0 / math.radians(10.0)  # Eq. 6.1: 5.729 per radian
KP_PER_DEG = 0.1  # Appendix C: THRESHRANGE / ERRANGE = 1.0 / 10.0

#: Eq. 4.1 pulse range of the CMPS03: 1 ms (0 deg) to 37 ms (360 deg).
PULSE_MIN_S = 1.0e-3
PULSE_MAX_S = 37.0e-3


def wrap_error_deg(ref_deg: float, meas_deg: float) -> float:
    """Heading error of Eq. 3.1, degrees, turning the short way.

    ``e = ref - meas``, plus 360 if it is below -180, minus 360 if above 180 (inputs are
    first reduced modulo 360 so any angles work). The result is in [-180, 180].
    """
    e = math.fmod(ref_deg - meas_deg, 360.0)
    if e < -180.0:
        e += 360.0
    elif e > 180.0:
        e -= 360.0
    return e


def bias_from_error_compass(error_compass_rad: float, kc_per_rad: float = KC_PER_RAD) -> float:
    """The thesis's law in compass angles (clockwise): ``B = -K_c e`` (Sec. 3.2.2)."""
    return -kc_per_rad * error_compass_rad


def bias_from_error_world(error_world_rad: float, kc_per_rad: float = KC_PER_RAD) -> float:
    """The same law in fishtrack's counter-clockwise world frame: ``B = +K_c e``."""
    return kc_per_rad * error_world_rad


def world_to_compass_deg(world_deg: float, north_world_deg: float = 90.0) -> float:
    """Compass reading (clockwise from north, [0, 360)) of a world heading (CCW from +x)."""
    return (north_world_deg - world_deg) % 360.0


def compass_to_world_deg(compass_deg: float, north_world_deg: float = 90.0) -> float:
    """World heading (CCW from +x, [0, 360)) of a compass reading (clockwise from north)."""
    return (north_world_deg - compass_deg) % 360.0


def compass_angle_from_pulse(high_time_s: float) -> float:
    """Eq. 4.1: the compass angle, degrees, from the PWM high time ``t_H`` in seconds.

    ``theta = (t_H * 1000 - 1) / 0.1`` degrees (the thesis multiplies by pi/180 for
    radians): 1 ms is 0 deg, 18.5 ms is 175 deg, 37 ms is 360 deg. High times outside
    [1 ms, 37 ms] are not compass readings and raise `ModelError`.
    """
    t = float(high_time_s)
    if not (PULSE_MIN_S - 1e-12 <= t <= PULSE_MAX_S + 1e-12):
        raise ModelError(f"compass pulse high time {t * 1000:g} ms is out of range: expected 1 to 37 ms "
                         f"(Eq. 4.1, CMPS03); the sensor may be disconnected or disturbed")
    return (t * 1000.0 - 1.0) / 0.1


def compass_pulse_from_angle(compass_deg: float) -> float:
    """Inverse of Eq. 4.1: the PWM high time, s, of a compass angle in [0, 360]."""
    if not 0.0 <= compass_deg <= 360.0:
        raise ModelError(f"compass angle must be in [0, 360] degrees, but got {compass_deg}")
    return (compass_deg * 0.1 + 1.0) / 1000.0


@dataclass
class FirmwareController:
    """Software twin of Appendix C's SETACTUATOR and SETVALS (proportional control).

    The firmware's own heading (``COMPVAL2 = -0.18 x (pulse - offset)``) is a
    counter-clockwise angle, so in it ``BIAS = HEADERROR x KP`` has no minus sign: it is
    the world-frame law ``B = +K_c e``. This class takes world headings (degrees CCW);
    the tank-specific pulse calibration (OFFSET 10250 us, 0.18 deg/us) is replaced by
    Eq. 4.1 and `world_to_compass_deg` upstream.

    Parameters
    ----------
    heading_ref_deg : float
        HEADINGDES, world degrees.
    kp_per_deg : float
        KP (0.1 per degree = 5.729 per radian).
    duty_low_max, duty_high_min : float
        SETVALS clamps (700 and 300 of 1000): they saturate the bias at 1.4.
    """

    heading_ref_deg: float
    kp_per_deg: float = KP_PER_DEG
    duty_low_max: float = 700.0
    duty_high_min: float = 300.0
    head_error_deg: float = field(default=0.0, init=False)
    bias: float = field(default=0.0, init=False)
    signal_low: float = field(default=0.0, init=False)  # INIT: SIGNALL 0
    signal_high: float = field(default=DUTY_FULL, init=False)  # INIT: SIGNALH 1000

    def set_actuator(self, measured_deg: float) -> float:
        """SETACTUATOR: wrap the error (Eq. 3.1), ``BIAS = e KP``, ``ACTSIGNAL = 500 BIAS``.

        Returns the unclamped bias. Negative ACTSIGNAL (turn right) lowers the high duty;
        positive (turn left) raises the low duty.
        """
        self.head_error_deg = wrap_error_deg(self.heading_ref_deg, measured_deg)
        self.bias = self.head_error_deg * self.kp_per_deg
        act = self.bias * DUTY_NEUTRAL
        if act < 0.0:
            self.signal_high, self.signal_low = DUTY_FULL + act, 0.0
        else:
            self.signal_low, self.signal_high = act, DUTY_FULL
        return self.bias

    def set_vals(self) -> tuple[int, int]:
        """SETVALS: clamp the signals to 0..1000, truncate to integers, apply 700 / 300.

        Returns ``(duty_low, duty_high)`` (DUTYL, DUTYH).
        """
        out_low = min(max(self.signal_low, 0.0), DUTY_FULL)
        out_high = min(max(self.signal_high, 0.0), DUTY_FULL)
        duty_low, duty_high = int(out_low), int(out_high)  # F>D truncates
        duty_low = min(duty_low, int(self.duty_low_max))
        duty_high = max(duty_high, int(self.duty_high_min))
        return duty_low, duty_high

    def step(self, measured_deg: float) -> float:
        """One compass reading -> the effective bias of the resulting duties (Eq. 2.17)."""
        self.set_actuator(measured_deg)
        return duties_to_bias(*self.set_vals())
