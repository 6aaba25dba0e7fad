"""``python -m lander``: the command line."""

import sys

from lander.cli import main

sys.exit(main())
