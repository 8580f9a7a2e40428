"""Scene sizes and memory: estimated from the counts, before anything is allocated."""

import math
import os

import numpy as np

#: (3, N) arrays a scene may hold in its dtype: x, v, f and the work arrays of
#: the hungriest method (rk45: 7 stages of dx and dv, and an error estimate).
_STATE_ARRAYS = 3 + 32
#: float64 temporaries per particle while building: positions and velocities
#: (n, 3), index grids, and the copies Scene.add_particles makes [bytes].
_BUILD_BYTES = 112
#: bytes per spring: int64 pairs in the builder, the scene and the output
#: (several copies), float64 ks, kd, rest and their copies in the plan.
_SPRING_BYTES = 160
#: used when the machine's physical memory cannot be read [bytes].
FALLBACK_MEMORY = 16 * 2 ** 30


#: bytes per particle of the neighbour search besides the list: the cell
#: sort (cell, order, counts: int64), the list's ``ptr`` (int64) and the
#: positions at the last build and sorted into cells (3 each, in the dtype).
_NEIGHBOR_INDEX_BYTES = 4 * 8
#: bytes per neighbour-list entry (``nbr``, int32: a full list, both i-j and j-i).
_NEIGHBOR_BYTES = 4
#: The densest packing of equal spheres (Kepler, pi / sqrt(18)).
_KEPLER = math.pi / math.sqrt(18.0)
#: Densest Lennard-Jones matter the estimate allows [1/sigma^3]: the fcc
#: solid at the triple point has 0.97, and 1.5 needs pressures of order
#: 10^2 epsilon/sigma^3 (the r^-12 wall).
_LJ_DENSITY = 1.5


def neighbors_per_particle(lennard_jones=None, contact=None, radii=(), n=0):
    """Estimated neighbour-list entries per particle (a Python int).

    Parameters
    ----------
    lennard_jones, contact : dict, optional
        The checked [lennard_jones] and [contact] tables.
    radii : sequence of float
        The ``radius`` of each particle block [m].
    n : int
        Particles in the scene (the list holds at most ``n - 1`` per particle).

    Notes
    -----
    The list holds every pair within ``range + skin`` (the skin's default as
    :class:`fastparticles.forces.pairs.PairStage` picks it, before any cut to
    a periodic box).  Nothing bounds it in general (all particles in one
    cell: ``n - 1`` each), so this counts what the force allows:

    * Contact: spheres of the smallest positive radius ``r`` (overlapping
      little) whose centres lie within ``D = range + skin`` fit in a ball
      of radius ``D + r``: at most ``pi / sqrt(18) ((D + r) / r)^3`` of
      them (Kepler).  Particles of radius 0 hold no others off and are not
      counted.
    * Lennard-Jones: a density of at most 1.5 / sigma^3 (the r^-12 wall),
      so ``1.5 (4/3) pi ((cutoff + skin) / sigma)^3``.
    """
    from ..forces.pairs import SKIN_FRACTION

    # A table whose key failed its check lacks it (already reported): not counted.
    if lennard_jones is not None and not {"cutoff", "sigma", "skin"} <= lennard_jones.keys():
        lennard_jones = None
    if contact is not None and "skin" not in contact:
        contact = None
    positive = [r for r in radii if r > 0]
    ranges = []
    if lennard_jones is not None:
        ranges.append(lennard_jones["cutoff"])
    if contact is not None and positive:
        ranges.append(2.0 * max(positive))
    if not ranges:
        return 0
    skins = [t["skin"] for t in (lennard_jones, contact) if t is not None and t["skin"] is not None]
    most = max(n - 1, 0)
    try:  # 1e308 m of cutoff, or a radius of 1e-320 m: more than n - 1, not an error
        reach = max(ranges) + (max(skins) if skins else SKIN_FRACTION * max(ranges))
        count = 0.0
        if contact is not None and positive:
            r = min(positive)
            count = max(count, _KEPLER * ((reach + r) / r) ** 3)
        if lennard_jones is not None:
            count = max(count, _LJ_DENSITY * 4.0 / 3.0 * math.pi
                        * (reach / lennard_jones["sigma"]) ** 3)
    except OverflowError:
        return most
    return min(most, math.ceil(count)) if math.isfinite(count) else most


def memory_needed(particles, springs=0, dtype=np.float64, read=0, neighbors=0):
    """Estimated peak memory to build and run a scene [bytes].

    Parameters
    ----------
    particles, springs : int
        Particle and spring counts (Python ints: no overflow).
    dtype : {float64, float32}
        The scene's dtype.
    read : int
        Bytes read from referenced files.
    neighbors : int
        Neighbour-list entries per particle (:func:`neighbors_per_particle`;
        0: no pair force).

    Notes
    -----
    Per particle: :data:`_STATE_ARRAYS` 3-vectors and mass, 1/mass in the
    dtype, a pin flag, and float64 build temporaries; per spring its pairs
    and parameters (and the implicit methods' 3x3 blocks); with a pair
    force, the neighbour search's index arrays and ``neighbors`` list
    entries of 4 bytes.  The estimate is meant to be above what a run uses,
    not exact.
    """
    item = np.dtype(dtype).itemsize
    per_particle = (3 * _STATE_ARRAYS + 2) * item + 1 + _BUILD_BYTES
    if neighbors:
        per_particle += _NEIGHBOR_INDEX_BYTES + 6 * item + neighbors * _NEIGHBOR_BYTES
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


