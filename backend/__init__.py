"""The rehabilitation session platform: API, worker and session processes.

Every process of the application runs at most one control loop (a session process)
or serves requests (API, worker). A multi-threaded BLAS pool helps none of them: after
each small matrix operation (ILC updates, model builds) its idle threads spin on the
other cores, where the next session's control loop or the API would run
(`rehab bench fidelity --station exo3d_fes`: 184x real time with the default pool,
226x with one thread on the 2-core reference machine). So the pools are limited to one
thread unless the environment says otherwise; this must happen before numpy is
imported, which is why it is here.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
