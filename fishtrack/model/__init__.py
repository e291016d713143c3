"""The swimmer model of Mazumdar (2007), Chapters 2-4: dynamics, thrust, bias, heading control.

Pure functions and small classes; parameters in `ModelParams` (Appendix A defaults).
`simulate` runs it open or closed loop with `scipy.integrate.solve_ivp`.
"""
from fishtrack.model.bias import bias_to_deflections, bias_to_moments, duties_to_bias, moments_to_bias, saturate_bias
from fishtrack.model.controller import (
                                        FirmwareController,
                                        bias_from_error_compass,
                                        bias_from_error_world,
                                        compass_angle_from_pulse,
                                        compass_pulse_from_angle,
                                        wrap_error_deg,
)
from fishtrack.model.dynamics import Dynamics, moment_arms
from fishtrack.model.params import CHAPTER2_PARAMS, THESIS_HAND_TUNED, ModelParams, params_from_dict, params_to_dict
from fishtrack.model.simulate import simulate
from fishtrack.model.thrust import lighthill_thrust_n, reynolds_number, tail_deflection_eq29, thrust_components

__all__ = [
    "ModelParams", "CHAPTER2_PARAMS", "THESIS_HAND_TUNED", "params_from_dict", "params_to_dict", "simulate",
    "Dynamics", "moment_arms", "thrust_components", "lighthill_thrust_n", "tail_deflection_eq29",
    "reynolds_number", "bias_to_moments", "bias_to_deflections", "moments_to_bias", "duties_to_bias",
    "saturate_bias", "FirmwareController", "wrap_error_deg", "bias_from_error_compass", "bias_from_error_world",
    "compass_angle_from_pulse", "compass_pulse_from_angle",
]
