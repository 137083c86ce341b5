"""`python -m sitl`: the same as `humaq sitl`."""

import sys

from sitl.cli import main

sys.exit(main())
