"""Numba kernels: pure functions over arrays and scalars.

Argument order is always inputs, parameters, outputs.  Particle arrays are
structure-of-arrays, shape (3, N) and C-contiguous, so the loop over particles
runs over unit-stride memory.  No kernel checks indices: the Python layer has
checked them before they get here.
"""
