"""Numba kernels: pure functions over arrays and scalars.

Argument order is always inputs, parameters, outputs.  Particle arrays are
structure-of-arrays, shape (3, N) and C-contiguous, so the loop over particles
runs over unit-stride memory.  No kernel checks indices: the Python layer has
checked them before they get here.

The physics several kernels share (gravity and drag, the plane distance and
response, the spring force, the CSR gather, dot products, the minimum image)
is written once in ``_lanes`` and called.  Every cached kernel's name carries
a hash of this package's sources (``fastparticles._jit.source_tag``), so an
edit to any kernel recompiles every kernel that may have inlined it.
"""
