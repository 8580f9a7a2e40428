"""Brute-force NumPy Lennard-Jones reference: all pairs, minimum image.

O(N^2) memory and time: for a few hundred atoms only (4^3 fcc cells = 256).
It is the independent check of LAMMPS's LJ melt (``bench/lammps_ref.py``)
and, later, of fastparticles' cell and Verlet lists: no list, so no pair is
ever missed.

The potential is LAMMPS's ``lj/cut`` without shift: for r < rc,
``u(r) = 4 eps ((sigma/r)^12 - (sigma/r)^6)`` and the force is its exact
gradient; zero beyond rc.  The integrator is LAMMPS's ``fix nve``
(velocity Verlet, kick-drift-kick with the force of the new positions).
"""

import numpy as np


def _pairs(x, box, cutoff):
    """Minimum-image separations ``x_i - x_j`` (N, N, 3), r^2, and the mask
    of pairs inside the cut-off (i != j)."""
    if np.any(box < 2.0 * cutoff):
        raise ValueError(f"box {box} must be at least twice the cut-off {cutoff} "
                         f"on every side for the minimum image to be the only image")
    d = x[:, None, :] - x[None, :, :]
    d -= box * np.rint(d / box)
    r2 = np.einsum("ijk,ijk->ij", d, d)
    inside = r2 < cutoff * cutoff
    np.fill_diagonal(inside, False)
    return d, r2, inside


def forces(x, box, epsilon=1.0, sigma=1.0, cutoff=2.5):
    """LJ forces and potential energy of a periodic box.

    Parameters
    ----------
    x : (N, 3) ndarray
        Positions [sigma]; any image (wrapped or not).
    box : (3,) array_like
        Periodic box lengths [sigma], each >= 2 * cutoff.
    epsilon, sigma, cutoff : float
        Well depth [energy], length scale and cut-off [length].

    Returns
    -------
    f : (N, 3) ndarray
        Forces [epsilon / sigma].
    pe : float
        Total potential energy [epsilon] (unshifted, as ``lj/cut``).
    npairs : int
        Pairs inside the cut-off (each once): pe - npairs * u(rc) is the
        energy of the shifted potential, the one velocity Verlet conserves.
    """
    box = np.asarray(box, dtype=np.float64)
    d, r2, inside = _pairs(np.asarray(x, dtype=np.float64), box, cutoff)
    inv2 = np.where(inside, sigma * sigma / np.where(inside, r2, 1.0), 0.0)
    inv6 = inv2 ** 3
    # F_ij = 24 eps (2 s^12/r^12 - s^6/r^6) / r^2 * (x_i - x_j)
    fmag = np.where(inside, 24.0 * epsilon * inv6 * (2.0 * inv6 - 1.0) * inv2 / (sigma * sigma), 0.0)
    f = np.einsum("ij,ijk->ik", fmag, d)
    pe = 0.5 * float(np.sum(4.0 * epsilon * inv6 * (inv6 - 1.0)))
    return f, pe, int(np.count_nonzero(inside)) // 2


def u_cut(epsilon=1.0, sigma=1.0, cutoff=2.5):
    """``u(rc)`` [epsilon]: the jump of ``lj/cut``'s energy at the cut-off."""
    s6 = (sigma / cutoff) ** 6
    return 4.0 * epsilon * s6 * (s6 - 1.0)


def verlet(x, v, box, steps, dt=0.005, mass=1.0, epsilon=1.0, sigma=1.0,
           cutoff=2.5):
    """Velocity Verlet for ``steps`` steps, as LAMMPS's ``fix nve``.

    Parameters
    ----------
    x, v : (N, 3) ndarray
        Initial positions [sigma] and velocities [sigma / tau]; not changed.
    box : (3,) array_like
        Periodic box lengths [sigma].
    steps : int
        Number of steps.
    dt : float
        Time step [tau].
    mass, epsilon, sigma, cutoff : float
        As in :func:`forces`.

    Returns
    -------
    x, v : (N, 3) ndarray
        After ``steps`` steps; positions unwrapped (never folded back).
    energies : (steps + 1, 3) ndarray
        Per step: potential, kinetic and shifted total energy [epsilon].
    """
    if not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an int >= 0, got {steps!r}")
    x = np.array(x, dtype=np.float64)
    v = np.array(v, dtype=np.float64)
    kw = dict(epsilon=epsilon, sigma=sigma, cutoff=cutoff)
    shift = u_cut(**kw)
    f, pe, npairs = forces(x, box, **kw)
    energies = np.empty((steps + 1, 3))

    def record(k):
        ke = 0.5 * mass * float(np.sum(v * v))
        energies[k] = (pe, ke, pe - npairs * shift + ke)

    record(0)
    half = 0.5 * dt / mass
    for k in range(steps):
        v += half * f
        x += dt * v
        f, pe, npairs = forces(x, box, **kw)
        v += half * f
        record(k + 1)
    return x, v, energies
