"""Parameter values whose checks run in the slow tier (``pytest -m slow``,
which CI runs too).

The float32 copies of the bit-for-bit checks of the parallel, compiled
stepping and pair kernels each compile a second set of kernels (about a
minute of Numba compilation in all on 2 cores): the default ``pytest`` keeps
float32 covered by the tests of ``test_float32.py``, the analytic float32
checks and the serial kernel tests, and leaves these copies to the slow tier.
"""

import numpy as np
import pytest

#: float32 as a parameter value of the slow tier.
F32_SLOW = pytest.param(np.float32, marks=pytest.mark.slow, id="float32")
