"""Model parameter files (TOML): reading with validation, atomic writing.

The file is flat ``key = value`` pairs, one per `fishtrack.model.ModelParams` field, the
unit in the key (``mass_kg = 0.34``); a value may also be a string with its unit
(``mass_kg = "0.34 kg"``), which must be the key's unit. Optional tables ``[fit]`` and
``[meta]`` hold information written by ``fishtrack fit-model`` and are not parameters.
"""
from __future__ import annotations

from pathlib import Path

from fishtrack.config import read_toml, to_toml
from fishtrack.errors import ConfigError
from fishtrack.io.tables import write_text

#: Tables a parameter file may carry besides the parameters (ignored when reading).
INFO_TABLES = ("fit", "meta")


def read_model_params(path):
    """Read a model parameter TOML file into `ModelParams`.

    Raises
    ------
    ConfigError
        Missing or invalid file, unknown keys, wrong units or types (naming the file and key).
    ModelError
        Values that make no physical sense, e.g. a negative mass or area (naming the
        parameter).
    """
    from fishtrack.model.params import params_from_dict

    path = Path(path)
    values = read_toml(path)
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict):
            if key not in INFO_TABLES:
                raise ConfigError(f"'{path}': unknown table [{key}]; a model parameter file holds "
                                  f"key = value pairs and optionally {['[' + t + ']' for t in INFO_TABLES]}")
            continue
        flat[key] = value
    return params_from_dict(flat, source=str(path))


def read_model_info(path) -> dict:
    """The informational tables (``[fit]``, ``[meta]``) of a parameter file, as dicts."""
    values = read_toml(Path(path))
    return {k: v for k, v in values.items() if isinstance(v, dict)}


def write_model_params(params, path, *, info: dict | None = None, header: str | None = None) -> Path:
    """Write `ModelParams` (and optional ``{table: {key: value}}`` info) atomically as TOML."""
    from fishtrack.model.params import params_to_dict

    body = dict(params_to_dict(params))
    for table, content in (info or {}).items():
        if table not in INFO_TABLES:
            raise ConfigError(f"write_model_params: info table must be one of {list(INFO_TABLES)}, but got {table!r}")
        body[table] = {k: v for k, v in content.items() if not isinstance(v, dict)}
    lines = ["# fishtrack model parameters: SI units, named in each key (see README, 'The model')"]
    if header:
        lines.extend(f"# {line}" for line in header.splitlines())
    return write_text("\n".join(lines) + "\n" + to_toml(body), path)
