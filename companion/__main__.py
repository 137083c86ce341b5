"""`python -m companion ...` = `humaq companion ...`."""

import sys

from companion.cli import main

sys.exit(main())
