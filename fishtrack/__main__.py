import sys

from fishtrack.app.cli import main

sys.exit(main())
