"""``python -m fishtrack``: run the fishtrack command line and exit with its status."""

import sys

from fishtrack.app.cli import main

sys.exit(main())
