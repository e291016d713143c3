"""Print pip constraints pinning each runtime dependency to the oldest release pyproject allows.

``numpy>=1.26`` becomes ``numpy==1.26.*``: the oldest supported minor series, at its
latest patch. Read from pyproject.toml itself, so the floors and what CI tests cannot drift.
"""
import re
import sys
import tomllib
from pathlib import Path

pyproject = tomllib.loads(Path(sys.argv[1] if len(sys.argv) > 1 else "pyproject.toml").read_text())
for requirement in pyproject["project"]["dependencies"]:
    match = re.fullmatch(r"\s*([A-Za-z0-9_.\-]+)\s*>=\s*([0-9.]+)\s*", requirement.split(";")[0])
    if match is None:
        sys.exit(f"pyproject.toml: dependency {requirement!r} has no '>=' floor to test")
    print(f"{match.group(1)}=={match.group(2)}.*")
