"""`fishtrack`'s command line run in the test process, its output captured."""
from __future__ import annotations

from fishtrack.app.cli import main


def cli(argv, capsys) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``fishtrack ARGV`` (`capsys`: pytest's fixture)."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err
