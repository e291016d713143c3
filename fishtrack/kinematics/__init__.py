"""From points to kinematics: calibration (pixels to metres) and the analysis."""
