"""Energy sums, accumulated in float64 in a fixed (serial) order."""

import numpy as np

from .._jit import jit


@jit
def kinetic(vs, mass):
    """``sum 1/2 m |v|^2`` [J]."""
    e = 0.0
    for i in range(vs.shape[1]):
        v2 = np.float64(vs[0, i]) ** 2 + np.float64(vs[1, i]) ** 2 + np.float64(vs[2, i]) ** 2
        e += 0.5 * np.float64(mass[i]) * v2
    return e


@jit
def gravity_potential(xs, mass, gx, gy, gz):
    """``-sum m G.x`` [J]."""
    e = 0.0
    for i in range(xs.shape[1]):
        e -= np.float64(mass[i]) * (gx * np.float64(xs[0, i]) + gy * np.float64(xs[1, i])
                                    + gz * np.float64(xs[2, i]))
    return e


@jit
def spring_potential(xs, a, b, ks, rest):
    """``sum 1/2 ks (L - r)^2`` [J]."""
    e = 0.0
    for s in range(a.shape[0]):
        i = a[s]
        j = b[s]
        lx = np.float64(xs[0, i]) - np.float64(xs[0, j])
        ly = np.float64(xs[1, i]) - np.float64(xs[1, j])
        lz = np.float64(xs[2, i]) - np.float64(xs[2, j])
        stretch = (lx * lx + ly * ly + lz * lz) ** 0.5 - np.float64(rest[s])
        e += 0.5 * np.float64(ks[s]) * stretch * stretch
    return e
