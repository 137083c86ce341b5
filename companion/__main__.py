"""`python -m companion ...` = `humaq companion ...`."""

import sys

from companion.cli.run import main

sys.exit(main())
