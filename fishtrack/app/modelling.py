"""``fishtrack simulate`` and ``fishtrack fit-model``: the swimmer model, run and fitted to trials."""
from __future__ import annotations

import math
import re
from pathlib import Path

from fishtrack.errors import ModelError
from fishtrack.io.tables import write_csv
from fishtrack.io.trials import read_trial_dir
from fishtrack.model import ModelParams, simulate
from fishtrack.model.compare import DEFAULT_FIT, Trial, fit_corrections
from fishtrack.model.params_file import read_model_params, write_model_params
from fishtrack.model.simulate import DEFAULT_DURATION_S, DEFAULT_SAMPLE_HZ


def run_simulate(*, out, bias=None, h1_m=None, h2_m=None, duration_s=None, closed_loop=False,
                 heading_ref_deg=None, heading0_deg=0.0, sample_hz=None, params_path=None,
                 output_hz=50.0) -> Path:
    """Simulate the swimmer model and write SIM.csv (`schema.SIM_COLUMNS`).

    Defaults: 30 s, bias 0, compass at 0.25 Hz (the prototype's), Appendix A parameters
    (or `params_path`, a TOML file as written by ``fit-model``).
    """
    params = read_model_params(params_path) if params_path is not None else ModelParams()
    sim = simulate(params, duration_s=DEFAULT_DURATION_S if duration_s is None else duration_s,
                   bias=bias, h1_m=h1_m, h2_m=h2_m, closed_loop=closed_loop, heading_ref_deg=heading_ref_deg,
                   heading0_deg=heading0_deg, sample_hz=DEFAULT_SAMPLE_HZ if sample_hz is None else sample_hz,
                   output_hz=output_hz)
    return write_csv(sim, out, float_format="%.9g")


def _trial_model_inputs(summary: dict, name: str):
    """``(bias, h1_m, h2_m)`` of an analysed trial, from its summary.json (or its config)."""
    def num(v):
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None

    def find(keys, dicts):
        for d in dicts:
            for k in keys:
                v = num(d.get(k))
                if v is not None:
                    return v
        return None

    config = summary.get("config") if isinstance(summary.get("config"), dict) else {}
    nested = [config] + [v for v in config.values() if isinstance(v, dict)]
    if summary.get("model_input") == "h1h2":
        h1, h2 = num(summary.get("model_h1_m")), num(summary.get("model_h2_m"))
    else:
        h1, h2 = find(("h1_m", "h1"), nested), find(("h2_m", "h2"), nested)
    bias = find(("model_bias", "bias"), [summary] + nested)
    if h1 is not None and h2 is not None:
        return bias, h1, h2
    if bias is None:
        raise ModelError(f"trial '{name}': summary.json records no bias nor h1/h2; analyze it with --bias B "
                         f"(or --h1 M --h2 M) before fit-model")
    return bias, None, None


def run_fit_model(trial_dirs, *, out, params_path=None, factors=None, holdout=None):
    """Fit the model's correction factors to analysed trials; write MODEL.toml atomically.

    Each trial folder (from ``analyze --bias B`` or ``--h1/--h2``) gives its kinematics.csv
    and, from summary.json, its bias or deflections. `holdout` (folders) are judged
    only; without it every trial is judged by leave-one-out cross-validation.

    Returns
    -------
    compare.FitResult
        The fit (its factors, uncertainties and held-out errors); the file is at `out`.
    """
    params = read_model_params(params_path) if params_path is not None else ModelParams()
    dirs = list(trial_dirs) + [d for d in (holdout or []) if d not in list(trial_dirs)]
    trials, names = [], []
    for d in dirs:
        info = read_trial_dir(d)
        if info["error"] is not None or info["summary"] is None or info["kinematics"] is None:
            raise ModelError(f"trial '{d}': {info['error'] or 'no kinematics.csv'}; expected a folder written "
                             f"by 'fishtrack analyze'")
        name = str(d)
        bias, h1, h2 = _trial_model_inputs(info["summary"], name)
        trials.append(Trial(kinematics=info["kinematics"], bias=bias, h1_m=h1, h2_m=h2, name=name))
        names.append(name)
    hold = set(str(d) for d in (holdout or []))
    fit_on = [n for n in names if n not in hold] if hold else None
    result = fit_corrections(trials, params=params, factors=tuple(factors or DEFAULT_FIT), fit_on=fit_on)
    fit_info = {f"{k}": v for k, v in result.factors.items()}
    fit_info.update({f"{k}_std": v for k, v in result.std.items()})
    fit_info["fit_trials"] = list(result.fit_trials)
    fit_info["rms_residual_m"] = result.cost
    for n, v in result.train.items():
        fit_info[f"train_rms_error_pct {n}"] = v
    for n, v in result.heldout.items():
        fit_info[f"heldout_rms_error_pct {n}"] = v
    write_model_params(result.params, out, info={"fit": _toml_safe_keys(fit_info)},
                       header="fitted by 'fishtrack fit-model'; [fit] records the fit and is not read back")
    return result


def _toml_safe_keys(d: dict) -> dict:

    return {re.sub(r"[^A-Za-z0-9_-]", "_", k): v for k, v in d.items()}
