"""`python -m sim`: the simulated vehicle process (same as `mavctl sim`)."""

import sys

from sim.service.cli import main

sys.exit(main())
