"""`python -m ppc_gym.cli`: the `ppc-gym` command."""

import sys

from ppc_gym.cli import main

sys.exit(main())
