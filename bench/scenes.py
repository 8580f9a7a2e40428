"""The benchmark scenes, built once for fastparticles and for the NumPy
baseline (``baseline_numpy``) with the same numbers."""

import numpy as np

import fastparticles as fp
from fastparticles import builders

G = (0.0, 0.0, -9.81)
DRAG = 0.1
PLANE = dict(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), restitution=0.5, friction=0.2)
RAIN_DT = 1e-3
CLOTH_DT = 1e-4
CLOTH_SPRINGS = ((200.0, 0.05), (50.0, 0.02))  # (ks, kd) structural, shear


def rain_arrays(n, landed=False, seed=0):
    """Positions and velocities (n, 3): falling from 2..10 m (no contact in a
    benchmark's few hundred steps), or resting on the ground (``landed``:
    every particle in contact every step)."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3))
    if landed:
        x[:, 2] = 0.0
        v = np.zeros((n, 3))
    else:
        x[:, 2] = 2.0 + 8.0 * x[:, 2]
        v = np.zeros((n, 3))
        v[:, 2] = -1.0
    return x, v


def rain(n, dtype=np.float64, landed=False, drag=True, plane=True):
    """Gravity, drag and one ground plane, unit masses."""
    x, v = rain_arrays(n, landed)
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, v=v, mass=1.0)
    s.add(fp.Gravity(G))
    if drag:
        s.add(fp.Drag(k=DRAG))
    if plane:
        s.add(fp.Plane(**PLANE))
    return s


def gravity_only(n, dtype=np.float64):
    return rain(n, dtype, drag=False, plane=False)


def cloth_side(n):
    return int(round(np.sqrt(n)))


def cloth_arrays(n):
    side = cloth_side(n)
    x, structural, shear, corners = builders.cloth((side, side), spacing=0.01,
                                                   origin=(0.0, 0.0, 0.5))
    return x, structural, shear, corners


def cloth(n, dtype=np.float64):
    """A square cloth of about n particles, pinned at two corners, with
    structural and shear springs, gravity, drag and the ground plane."""
    x, structural, shear, corners = cloth_arrays(n)
    s = fp.Scene(dtype=dtype)
    s.add_particles(x, mass=0.01)
    (ks1, kd1), (ks2, kd2) = CLOTH_SPRINGS
    s.add(fp.Springs(structural, ks=ks1, kd=kd1))
    s.add(fp.Springs(shear, ks=ks2, kd=kd2))
    s.pin(corners[:2])
    s.add(fp.Gravity(G))
    s.add(fp.Drag(k=0.0005))
    s.add(fp.Plane(**PLANE))
    return s
