"""Build and save the primitive library: ``python scripts/build_library.py --out FILE``."""

import sys

from tabletennis.cli import main  # tabletennis sets one BLAS thread before numpy loads

if __name__ == "__main__":
    sys.exit(main(["library", *sys.argv[1:]]))
