"""Train the gating network by REPS: ``python scripts/train.py`` = ``tabletennis train``."""

import sys

from tabletennis.cli import main  # tabletennis sets one BLAS thread before numpy loads

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
