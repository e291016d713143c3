"""Model parameters: Appendix A of the thesis, with units in the names, validated.

`ModelParams` is a frozen dataclass. Its defaults are Appendix A (Prototype A) of
Mazumdar (2007), plus the values the thesis leaves open, each chosen and explained in
the field's comment below (and in the README section "The model").

Appendix A's values are already the *corrected* ones of Chapter 5:
``added_mass_kg = 1.7 = 5 x 0.34`` (the translational-inertia correction),
``cd_surge = 6.6 = 0.3 x K_D(4) x 5.5`` and ``cd_sway = 13.2 = 1.1 x 4 x 3`` (the drag
corrections). `CHAPTER2_PARAMS` are the uncorrected Chapter 2 values, from which those
hand-tuned factors are measured.

The fitted correction factors (`inertia_factor`, `surge_drag_factor`,
`sway_drag_factor`, `rot_drag_factor`, `deflection_factor`) multiply the values above;
1.0 (0.2 for the deflection, the Chapter 6 correction) reproduces Appendix A.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from fishtrack.errors import ConfigError, ModelError

COUPLINGS = ("thesis", "rigid-body")


@dataclass(frozen=True)
class ModelParams:
    """Parameters of the planar swimmer model (Ch. 2), SI units in every name.

    Fields whose default is ``None`` are derived from others (see the properties
    ``cm_from_head``, ``tail_span``, ``wavelength``).
    """

    # -- Appendix A (Prototype A) ----------------------------------------------------
    mass_kg: float = 0.34
    added_mass_kg: float = 1.7  # = 5 x mass: includes the Ch. 5 inertia correction
    izz_kg_m2: float = 0.00075267
    added_izz_kg_m2: float = 0.00075267  # "comparable to Izz" (Sec. 2.2)
    tail_beat_hz: float = 2.0
    cd_surge: float = 6.6  # C_Di = 0.3 x K_D 4 x 5.5 (Ch. 5)
    cd_sway: float = 13.2  # C_Dj = 1.1 x K_D 4 x 3 (Ch. 5)
    max_moment_n_m: float = 1.41  # applied actuator moment M = max(M) of Eq. 2.17
    length_m: float = 0.2667  # L
    tail_char_length_m: float = 0.1052  # ltail: listed in Appendix A, used nowhere in Ch. 2
    actuator_from_head_m: float = 0.1486  # a
    tail_modulus_pa: float = 95650.0  # E
    tail_viscosity_pa_s: float = 90.0  # mu (material damping)
    area_surge_m2: float = 0.0053  # presented area, i direction
    area_sway_m2: float = 0.0115  # presented area, j direction (= nose + tail)
    area_nose_m2: float = 0.0053  # A_p1
    area_tail_m2: float = 0.0062  # A_p2
    # -- fluid --------------------------------------------------------------------------
    water_density_kg_m3: float = 1000.0
    water_viscosity_pa_s: float = 1.0e-3
    # -- fins (Eq. 2.1): Prototype A has no side fins, so their area is 0 ---------------
    cd_fin: float = 0.1  # Hoerner airfoil estimate (Sec. 2.4)
    fin_area_m2: float = 0.0
    # -- open in the thesis: values chosen here (see the README) ---------------------------
    # centre of mass from the head; None = L/2 (uniform load, Eq. 2.8 arms then follow)
    cm_from_head_m: float | None = None
    # tail span s(L) of Eq. 2.12; None = L - a (0.118 m). This reproduces the thesis's
    # 0.06 N for Table 5.1's B = 0 deflections; ltail = 0.105 m would give 0.047 N.
    tail_span_m: float | None = None
    # body wavelength for k = 2 pi / lambda of Eq. 2.11; None = L (about one wave on a
    # thunniform body). Its effect on thrust is about 1 % at the speeds reached.
    wavelength_m: float | None = None
    # Eq. 2.9 tail section, not in Appendix A: an *effective* second moment chosen so that
    # Eq. 2.9 with M = 1.41 N m gives 58 mm, 5 x Table 5.1's mean B = 0 deflection
    # (11.6 mm): the ~5x over-prediction of Fig. 5.4, undone by deflection_factor 0.2.
    tail_second_moment_m4: float = 3.866e-6
    tail_section_area_m2: float = 1.0e-3  # A_c (25 x 51 mm ellipse)
    tail_density_kg_m3: float = 1000.0  # rho_device ("very similar" to water, Sec. 2.2)
    tail_mass_per_length_kg_m: float = 0.0  # m_l: rho_device A_c already is the section's mass
    # -- corrections (fitted by fit-model) ------------------------------------------------
    deflection_factor: float = 0.2  # Ch. 6: Eq. 2.9 over-predicts H by ~5
    inertia_factor: float = 1.0  # x (m + m_add)
    surge_drag_factor: float = 1.0  # x C_Di in Eq. 2.1
    sway_drag_factor: float = 1.0  # x C_Dj in Eq. 2.2 and Eqs. 2.6-2.7
    rot_drag_factor: float = 1.0  # x C_Dj in Eqs. 2.4-2.5
    rot_inertia_factor: float = 1.0  # x (Izz + I_add)
    # -- model options ------------------------------------------------------------------
    coupling: str = "thesis"  # 'thesis' (Eqs. 2.1-2.3 as written) | 'rigid-body'
    max_bias: float = 1.4  # |B| saturation: the duty clamps 300 / 700 of Appendix C
    # the bias whose tail swing runs from neutral to full on one side: 1 by Eq. 2.17; Ch. 6
    # found the prototype needs 1.4 (set 1.4 to model that: B = 1.4 then swings 0 -> full)
    full_swing_bias: float = 1.0
    compass_north_deg: float = 90.0  # world direction (CCW from +x) of magnetic north

    def __post_init__(self):
        validate_params(self)

    # -- derived ------------------------------------------------------------------------
    @property
    def cm_from_head(self) -> float:
        """Centre of mass from the head, m (default L / 2)."""
        return self.length_m / 2 if self.cm_from_head_m is None else self.cm_from_head_m

    @property
    def tail_length(self) -> float:
        """Length of the compliant tail L - a, m (Eqs. 2.9, 2.10, 2.15)."""
        return self.length_m - self.actuator_from_head_m

    @property
    def tail_span(self) -> float:
        """s(L) of Eq. 2.12, m (default L - a)."""
        return self.tail_length if self.tail_span_m is None else self.tail_span_m

    @property
    def wavelength(self) -> float:
        """Body-wave length, m (default L); k = 2 pi / wavelength."""
        return self.length_m if self.wavelength_m is None else self.wavelength_m

    @property
    def omega_rad_per_s(self) -> float:
        """Tail-beat angular frequency 2 pi f, rad/s."""
        return 2 * math.pi * self.tail_beat_hz

    def replace(self, **changes) -> ModelParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


#: Fields that must be > 0, and fields that must be >= 0.
_POSITIVE = ("mass_kg", "izz_kg_m2", "tail_beat_hz", "cd_surge", "cd_sway", "max_moment_n_m",
             "length_m", "tail_char_length_m", "actuator_from_head_m", "tail_modulus_pa",
             "area_surge_m2", "area_sway_m2", "area_nose_m2", "area_tail_m2",
             "water_density_kg_m3", "water_viscosity_pa_s", "cm_from_head_m", "tail_span_m",
             "wavelength_m", "tail_second_moment_m4", "deflection_factor", "inertia_factor",
             "surge_drag_factor", "sway_drag_factor", "rot_drag_factor", "rot_inertia_factor",
             "max_bias", "full_swing_bias")
_NON_NEGATIVE = ("added_mass_kg", "added_izz_kg_m2", "tail_viscosity_pa_s", "cd_fin", "fin_area_m2",
                 "tail_section_area_m2", "tail_density_kg_m3", "tail_mass_per_length_kg_m")


def validate_params(p: ModelParams) -> None:
    """Raise `ModelError` naming the first parameter that makes no physical sense."""
    for f in dataclasses.fields(p):
        value = getattr(p, f.name)
        if f.name == "coupling":
            if value not in COUPLINGS:
                raise ModelError(f"model parameter 'coupling': expected one of {list(COUPLINGS)}, "
                                 f"but got {value!r}")
            continue
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ModelError(f"model parameter '{f.name}': expected a number, but got {value!r}")
        if not math.isfinite(value):
            raise ModelError(f"model parameter '{f.name}': expected a finite number, but got {value!r}")
        if f.name in _POSITIVE and not value > 0:
            raise ModelError(f"model parameter '{f.name}' must be positive, but got {value!r}")
        if f.name in _NON_NEGATIVE and value < 0:
            raise ModelError(f"model parameter '{f.name}' must be >= 0, but got {value!r}")
    if not p.actuator_from_head_m < p.length_m:
        raise ModelError(f"model parameter 'actuator_from_head_m' ({p.actuator_from_head_m}) must be "
                         f"less than 'length_m' ({p.length_m})")
    if not 0 < p.cm_from_head < p.length_m:
        raise ModelError(f"model parameter 'cm_from_head_m' ({p.cm_from_head}) must lie inside the body "
                         f"(0, {p.length_m})")
    if p.full_swing_bias > 2:
        raise ModelError(f"model parameter 'full_swing_bias' must be <= 2, but got {p.full_swing_bias}")
    if p.max_bias > 2:
        raise ModelError(f"model parameter 'max_bias' must be <= 2 (Eq. 2.17), but got {p.max_bias}")


#: Chapter 2's uncorrected values: m_add = m, C_Di = 0.3 x 4, C_Dj = 1.1 x 4.
CHAPTER2_PARAMS = ModelParams(added_mass_kg=0.34, cd_surge=1.2, cd_sway=4.4)

#: The thesis's hand-tuned corrections, relative to `CHAPTER2_PARAMS` (Ch. 5):
#: translational inertia (m + m_add) 0.68 -> 2.04 kg (m_add x 5), C_Di x 5.5, C_Dj x 3.
THESIS_HAND_TUNED = {"inertia_factor": 2.04 / 0.68, "surge_drag_factor": 5.5,
                     "sway_drag_factor": 3.0, "rot_drag_factor": 3.0}

# -- dict / TOML conversion (the file itself: fishtrack.model.params_file) -----------------
_UNIT_SUFFIXES = ("_kg_m2", "_kg_m3", "_kg_m", "_n_m", "_pa_s", "_m2", "_m4", "_kg", "_hz", "_pa",
                  "_m", "_deg")
_UNIT_NAMES = {"_kg_m2": "kg m^2", "_kg_m3": "kg/m^3", "_kg_m": "kg/m", "_n_m": "N m", "_pa_s": "Pa s",
               "_m2": "m^2", "_m4": "m^4", "_kg": "kg", "_hz": "Hz", "_pa": "Pa", "_m": "m", "_deg": "deg"}
_UNIT_ALIASES = {"kg m^2": {"kg m^2", "kg*m^2", "kg m2", "kg.m^2", "kg m**2"},
                 "kg/m^3": {"kg/m^3", "kg/m3", "kg m^-3"}, "kg/m": {"kg/m", "kg m^-1"},
                 "N m": {"n m", "n*m", "nm", "n.m", "n-m"}, "Pa s": {"pa s", "pa*s", "pa.s", "pa-s"},
                 "m^2": {"m^2", "m2", "m**2"}, "m^4": {"m^4", "m4", "m**4"}, "kg": {"kg"}, "Hz": {"hz"},
                 "Pa": {"pa"}, "m": {"m"}, "deg": {"deg", "degrees"}}


def _unit_of(name: str) -> str | None:
    for suffix in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return _UNIT_NAMES[suffix]
    return None


def params_from_dict(values: dict, *, source: str = "model parameters") -> ModelParams:
    """Build `ModelParams` from a flat dict (a parsed TOML file).

    Values are numbers in the unit the key names, or strings ``"VALUE UNIT"`` whose unit
    must be that unit. Unknown keys and wrong units raise `ConfigError`; physically
    impossible values raise `ModelError`. Both name `source` and the key.
    """
    fields = {f.name: f for f in dataclasses.fields(ModelParams)}
    kwargs = {}
    for key, value in values.items():
        if key not in fields:
            stem = key.rsplit("_", 1)[0]
            near = [n for n in fields if n.startswith(stem + "_") or n == stem]
            hint = f"; did you mean {near[0]!r} (unit {_unit_of(near[0]) or 'none'})?" if near else ""
            raise ConfigError(f"'{source}': unknown model parameter {key!r}{hint}")
        if key == "coupling":
            if not isinstance(value, str):
                raise ConfigError(f"'{source}': key 'coupling' expected a string, but got {value!r}")
            kwargs[key] = value
            continue
        if isinstance(value, str):
            unit = _unit_of(key)
            parts = value.strip().split(None, 1)
            try:
                number = float(parts[0])
            except (ValueError, IndexError):
                raise ConfigError(f"'{source}': key {key!r} expected a number, but got {value!r}") from None
            given = parts[1].strip() if len(parts) > 1 else ""
            if unit is None:
                if given:
                    raise ConfigError(f"'{source}': key {key!r} is dimensionless, but got unit {given!r}")
            elif given.lower() not in _UNIT_ALIASES[unit]:
                raise ConfigError(f"'{source}': key {key!r} expected unit {unit!r}, but got "
                                  f"{given or 'no unit'!r} in {value!r}")
            value = number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"'{source}': key {key!r} expected a number, but got {value!r}")
        kwargs[key] = float(value)
    try:
        return ModelParams(**kwargs)
    except ModelError as exc:
        raise ModelError(f"'{source}': {exc}") from None


def params_to_dict(params: ModelParams) -> dict:
    """Plain dict of the explicit fields (derived ``None`` fields omitted)."""
    return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
            if getattr(params, f.name) is not None}
