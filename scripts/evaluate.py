"""Evaluate a gating policy: ``python scripts/evaluate.py`` = ``tabletennis evaluate``."""

import sys

from tabletennis.cli import main  # tabletennis sets one BLAS thread before numpy loads

if __name__ == "__main__":
    sys.exit(main(["evaluate", *sys.argv[1:]]))
