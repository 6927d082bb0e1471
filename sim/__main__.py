"""`python -m sim`: the simulated vehicle process (same as `mavctl sim`)."""

import sys

from sim.service.simulator import main

sys.exit(main())
