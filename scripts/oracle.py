"""The selection oracle: ``python scripts/oracle.py --episodes N [--no-generalize]``."""

import sys

from tabletennis.cli import main  # tabletennis sets one BLAS thread before numpy loads

if __name__ == "__main__":
    sys.exit(main(["oracle", *sys.argv[1:]]))
