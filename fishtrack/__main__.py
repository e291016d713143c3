import sys

from fishtrack.cli import main

sys.exit(main())
