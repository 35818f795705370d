"""`python -m ground.logs analyze|plot|report FILE ...` (the same commands as `ground log ...`)."""

import sys

from ground.logs.cli import main

sys.exit(main())
