import os
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# the tests' soil runs cache their assembled soils in a folder of their own, not the user's
os.environ.setdefault("RAILCOSIM_CACHE_DIR", tempfile.mkdtemp(prefix="railcosim-test-cache-"))


@pytest.fixture(scope="module")
def mkl_one_thread():
    """MKL (PARDISO, sparse products) on one thread for the tests of a module of small soils,
    restored after it.  On their 12k-DOF systems two MKL threads cost 3-4x the CPU of one
    (a co-simulation of 100 soil steps: 3.4 s CPU and 9-10 s wall against 1.0 s and 2-3 s, on
    the shared 2-core machine at load 11-16, 2026-12-15).  Not for test_soil_subsystem, which
    checks that meshing keeps MKL's thread count."""
    from railcosim.integrate.hht import mkl_runtime
    mkl = mkl_runtime()
    before = mkl.MKL_Get_Max_Threads()
    mkl.MKL_Set_Num_Threads(1)
    yield
    mkl.MKL_Set_Num_Threads(before)
