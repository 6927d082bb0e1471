"""`python -m sim`: the simulated vehicle service (same as `mavctl sim`, see sim.service)."""

import sys

from sim.service import main

sys.exit(main())
