"""Column, keypoint and key names, with their units, in one place.

Units live in the names: ``_px``, ``_m``, ``_s``, ``_rad``, ``_deg``, ``_hz``,
``_m_per_s``, ``_m_per_s2``, ``_per_m``, ``_bl`` (body lengths), ``_n`` (newtons).
Missing values are NaN, never 0 or -1.
"""

KEYPOINTS = ("head", "mid", "tail")

#: points.csv (from ``track``, ``pick``, ``analyze``; also ``*.truth.csv`` from ``synth``).
POINT_COLUMNS = (
    "frame",  # 0-based index of the decoded frame
    "time_s",  # frame / fps
    "head_x_px", "head_y_px",  # snout tip; x right, y down, (0, 0) = centre of top-left pixel
    "mid_x_px", "mid_y_px",  # midline point at the widest cross-section
    "tail_x_px", "tail_y_px",  # tail tip (trailing edge of the caudal fin, on the midline)
    "width_px",  # body width at `mid`, perpendicular to the midline
    "source",  # 'auto' | 'manual'
    "quality",  # [0, 1]
)
#: Automatic points with ``quality`` below this are the doubtful ones: the picker marks them
#: (its Q key jumps to the next) and the report counts them. `quality` is calibrated
#: (`fishtrack.points.quality`): below this, most frames have a point off by more than 3 px.
LOW_QUALITY = 0.5
POINT_COORD_COLUMNS = tuple(f"{k}_{a}_px" for k in KEYPOINTS for a in ("x", "y"))
POINT_SOURCES = ("auto", "manual")

#: kinematics.csv: the columns the contract requires (more may follow).
KINEMATICS_COLUMNS = (
    "frame", "time_s",
    "head_x_m", "head_y_m", "mid_x_m", "mid_y_m", "tail_x_m", "tail_y_m",
    "head_lateral_m", "mid_lateral_m", "tail_lateral_m",
    "heading_rad", "speed_m_per_s", "curvature_per_m",
)

#: summary.json: the keys the contract requires.
SUMMARY_KEYS = (
    "px_per_m", "fps", "n_frames", "n_frames_missing", "body_length_m",
    "tail_beat_hz", "tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m",
    "head_tail_phase_deg", "distance_m", "mean_speed_m_per_s", "mean_speed_bl_per_s",
    "turn_radius_m", "turn_radius_bl", "mean_turn_rate_deg_per_s",
)
#: summary.json figures with a 95 % interval, ``<key>_ci95 = [low, high]`` in the key's unit
#: (null where the figure is NaN or has no interval, e.g. the radius of a straight path).
CI95_KEYS = (
    "tail_beat_hz", "tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m", "head_tail_phase_deg",
    "mean_speed_m_per_s", "turn_radius_bl", "model_rms_error_pct",
)
#: summary.json keys present when a model comparison ran.
MODEL_SUMMARY_KEYS = ("model_rms_error_m", "model_rms_error_pct")

#: legacy.json: the 2007 script's own variable names (at least these).
LEGACY_KEYS = (
    "headDist", "tailDist", "medDist", "lengthValsM", "velValsM", "accelValsM",
    "totalDist", "turnRad", "phi_vals", "omega_vals",
)

#: The columns of a simulation, SIM.csv (u surge along the body, v sway, r yaw rate).
SIM_COLUMNS = (
    "time_s", "x_m", "y_m", "heading_rad", "u_m_per_s", "v_m_per_s", "r_rad_per_s",
    "thrust_n", "bias",
)

#: Defaults of the 2007 prototypes / script.
DEFAULT_BODY_WIDTH_M = 0.0508  # 2 inches, F_width_known in the script
DEFAULT_BODY_LENGTH_M = 0.254  # 10 inches, hard-coded in the script
