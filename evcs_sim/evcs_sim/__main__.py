"""``python -m evcs_sim``."""

import sys

from evcs_sim.main import main

sys.exit(main())
