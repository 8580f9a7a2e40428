"""Scene sizes and memory: estimated from the counts, before anything is allocated."""

import os

import numpy as np

#: (3, N) arrays a scene may hold in its dtype: x, v, f and the work arrays of
#: the hungriest method (rk45: 7 stages of dx and dv, and an error estimate).
_STATE_ARRAYS = 3 + 16
#: float64 temporaries per particle while building: positions and velocities
#: (n, 3), index grids, and the copies Scene.add_particles makes [bytes].
_BUILD_BYTES = 112
#: bytes per spring: int64 pairs in the builder, the scene and the output
#: (several copies), float64 ks, kd, rest and their copies in the plan.
_SPRING_BYTES = 160
#: used when the machine's physical memory cannot be read [bytes].
FALLBACK_MEMORY = 16 * 2 ** 30


def memory_needed(particles, springs=0, dtype=np.float64, read=0):
    """Estimated peak memory to build and run a scene [bytes].

    Parameters
    ----------
    particles, springs : int
        Particle and spring counts (Python ints: no overflow).
    dtype : {float64, float32}
        The scene's dtype.
    read : int
        Bytes read from referenced files.

    Notes
    -----
    Per particle: :data:`_STATE_ARRAYS` 3-vectors and mass, 1/mass in the
    dtype, a pin flag, and float64 build temporaries; per spring its pairs
    and parameters (and the implicit methods' 3x3 blocks).  The estimate is
    meant to be above what a run uses, not exact.
    """
    item = np.dtype(dtype).itemsize
    per_particle = (3 * _STATE_ARRAYS + 2) * item + 1 + _BUILD_BYTES
    return particles * per_particle + springs * (_SPRING_BYTES + 9 * item) + read


def memory_limit():
    """The memory a scene may need: this machine's physical memory [bytes].

    ``os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")``; where that
    cannot be read, :data:`FALLBACK_MEMORY` (16 GiB).
    """
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # not a POSIX system
        return FALLBACK_MEMORY
    return total if total > 0 else FALLBACK_MEMORY


def size_text(nbytes):
    for unit, scale in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes} bytes"


