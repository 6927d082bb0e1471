"""`python -m sim.service`: the simulated vehicle process (same as `mavctl sim`)."""

import sys

from sim.service.cli import main

sys.exit(main())
