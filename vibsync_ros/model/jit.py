"""numba for the model's compiled code, without the BLAS probe that costs a third of a start-up.

numba's CPU target imports numba.np.arraymath when the first compiled function is called or
loaded from the cache, and that module imports scipy.linalg (0.15-0.25 s of CPU, more than
numpy and numba themselves) only to decide whether np.correlate and np.convolve use BLAS.
The model's compiled code calls neither. Importing arraymath here, with that probe failing,
makes those two use numba's own loop; np.dot and np.linalg still import scipy's BLAS when
code that uses them is first compiled (test/test_sim_cli.py: np.dot). Modules that import this one
before the first compiled call (estimator.py: the node, vibsync-sim, vibsync-sweep) start
without scipy.
"""
from __future__ import annotations

import sys

import numba

_BLAS = "scipy.linalg.cython_blas"

if "numba.np.arraymath" not in sys.modules and _BLAS not in sys.modules:
    sys.modules[_BLAS] = None  # "import scipy.linalg.cython_blas" raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules[_BLAS]

__all__ = ["numba"]
