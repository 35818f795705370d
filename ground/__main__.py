"""`python -m ground ...`: the ground-station CLI (same as the `ground` console script)."""

import sys

from ground.cli import main

sys.exit(main())
