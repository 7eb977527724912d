"""One BLAS thread by default: the environment setting that reps and tabletennis share.

OpenBLAS rounds a product such as (3000, 810) @ (810, 3) differently on 1 and 2 threads, so a
seeded run (e.g. Mountain Car REPS) would otherwise depend on the machine's core count; and BLAS
threads only contend with the simulator's MuJoCo threads and with worker processes (on a loaded
2-core machine they made scipy's L-BFGS-B about 100 times slower). The BLAS libraries read these
variables once, when numpy is first imported, and subprocesses inherit them.
"""

import os

#: The variables that set the thread count of OpenBLAS, OpenMP and MKL.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_blas_threads() -> None:
    """Default every BLAS thread variable to 1; a value the user set is kept.

    Effective only before numpy is first imported: ``import reps`` and ``import tabletennis``
    call it, so a script gets it by importing either package before numpy.
    """
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
