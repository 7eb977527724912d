"""A MuJoCo table-tennis simulator whose gating network learns, by REPS, to select strokes."""

# One BLAS thread unless the user chose otherwise (reps.threads), before anything loads numpy:
# the simulator runs one MuJoCo thread per core, which BLAS threads would only contend with.
from reps.threads import limit_blas_threads

limit_blas_threads()

__version__ = "0.1.0"
