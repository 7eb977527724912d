"""Test-wide settings: one BLAS thread (MuJoCo threads need the 2 cores of CI).

Set here, before any test module imports numpy; subprocesses of the tests inherit it.
"""

from reps.threads import limit_blas_threads

limit_blas_threads()
