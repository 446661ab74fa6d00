"""One BLAS thread (as the node runs): the designs' many 161 x 161 eigenproblems are small,
and extra BLAS threads on a loaded 2-core machine slowed them tenfold."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
