"""``python -m tabletennis.cli``: the ``tabletennis`` command."""

import sys

from tabletennis.cli import main

sys.exit(main())
