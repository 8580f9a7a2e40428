"""Work-precision benchmark: run time against error, for every method, at
several sizes.

``fastparticles bench work-precision [--quick] [--sizes N ...] --out DIR``
calls :func:`run_work_precision`.  Three problems, each at every size N
(default 100, 1e3, 1e4, 1e5 particles; ``problems``):

- ``drag_projectile``: N independent particles under gravity and linear
  drag; reference: the closed form.
- ``cloth``: a side x side cloth (side = round(sqrt(N))) pinned at two
  corners, damped springs, under gravity;
- ``stiff_cloth``: a side x side cloth hanging from its top row and swinging,
  with stiff, strongly damped springs (omega_max dt >> 2 for the steps that
  its slow motion would allow); reference for both cloths: scipy's DOP853
  with the Numba derivative at rtol = atol = 1e-13 (1e-10 from 5e4
  particles, ``problems.ref_rtol``).

Methods come from the registry (``fastparticles.methods()``): adaptive ones
sweep the tolerance (``atol = rtol / 100``), the others ``dt``; a method that
refuses a scene is recorded as skipped with its message.  scipy's
``solve_ivp`` runs each of its methods twice: with the scene's own Numba
derivative (``scipy-RK45``) and with a plain NumPy derivative
(``scipy-RK45/numpy``, what a scipy user writes), and, for its implicit
methods, the Jacobian's sparsity pattern.  Error: the largest position error
at the end time [m].  Runs that blow up are recorded with status
``unstable``, not dropped.
"""

from .derivs import numpy_rhs_for, rhs_for, sparsity, y0_of
from .problems import PROBLEMS, SIZES, Problem, problems, side_of
from .report import markdown, speedups
from .run import SCIPY_METHODS, run_work_precision
from .sweep import FIELDS, run_problem

__all__ = ["run_work_precision", "run_problem", "problems", "Problem", "PROBLEMS", "SIZES",
           "SCIPY_METHODS", "FIELDS", "side_of", "rhs_for", "numpy_rhs_for", "sparsity",
           "y0_of", "speedups", "markdown"]
