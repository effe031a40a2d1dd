"""`python -m loki_gym`: the `loki` command."""

import sys

from loki_gym.cli import main

sys.exit(main())
