"""Print the README's Quick start commands, one per line, so CI runs exactly what a new user reads.

The commands are the non-blank, non-comment lines of the first ```bash block after the
"## Quick start" heading. Exits 1 (with a one-line reason) if there is no such block.
"""
import re
import sys
from pathlib import Path


def quickstart_commands(readme: str) -> list[str]:
    """The shell lines of the first bash block under '## Quick start'."""
    section = re.split(r"^## Quick start[ \t]*$", readme, maxsplit=1, flags=re.M)
    if len(section) < 2:
        raise ValueError("no '## Quick start' heading")
    block = re.search(r"^```bash[ \t]*\n(.*?)^```", section[1], flags=re.M | re.S)
    if block is None:
        raise ValueError("no ```bash block after '## Quick start'")
    return [line.strip() for line in block.group(1).splitlines() if line.strip() and not line.lstrip().startswith("#")]


if __name__ == "__main__":
    path = Path(sys.argv[1] if len(sys.argv) > 1 else "README.md")
    try:
        commands = quickstart_commands(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        sys.exit(f"{path}: {exc}")
    print("\n".join(commands))
