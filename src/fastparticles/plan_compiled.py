"""The compiled chunks of a Plan (``Plan.compiled_chunk``): whether a scene
qualifies, and the arguments of its loop (``kernels.stepping``,
``kernels.adaptive_loop``), built once per call of a method's driver.

A scene qualifies when its forces are gravity, drag, springs and force
fields (pins and point planes allowed; no pair force, sphere radii or
periodic wrap).  Without force fields the loop's derivative is the Plan's
one-pass (or staged spring) kernel; with them it is the Plan's staged
derivative (``Plan.derivative_stages``: each stage's kernel in stage order,
each field once, in the order added), so the bits are the Python path's.
"""

import numpy as np

from .forces import FieldsStage
from .kernels import adaptive_loop as kadapt
from .kernels import stepping as kstep
from .kernels import userfn as kuserfn

#: Stage order of the forces the loops run (``forces.KINDS``' order).
_ORDER = {"gravity": 0, "drag": 1, "springs": 2}

#: Derivative evaluations a scene's force fields take from Python before its
#: chunks run compiled.  The loops that call a user's function cannot be
#: cached on disk (``kernels.userfn``): every process compiles them, 1.3 s
#: (euler, verlet) to about 7 s (rk45) on the 2-core Xeon VM, and they save
#: about 8 us per evaluation at 1e3 particles.  Compiled at once, every short
#: run with a field would be slower than before; as in ski rental they are
#: compiled once the Python path has spent about what compiling costs, so a
#: run pays at most about twice the better of the two.  Loops this process
#: has already compiled for the same functions, method kind and dtype are
#: used at once.  0: compile at the first call.  The bits are the same either
#: way (``tests/test_compiled_fields.py``).
FIELD_COMPILE_AFTER = 200_000

# (field functions, loop kind, dtype) that ran compiled in this process; a
# bounded memory, like kernels.userfn's cache of field adders.
_FIELD_LOOPS: set[tuple] = set()
_FIELD_LOOPS_MAX = 256


def field_functions(forces):
    """The user functions of the force fields among ``forces`` (the Plan's
    stages), a tuple (empty without fields), or None when some stage is not
    one the compiled loops run, or not in the order they run it."""
    fns, last = (), -1
    for st in forces:
        rank = 3 if isinstance(st, FieldsStage) else _ORDER.get(st.lane, None)
        if rank is None or rank <= last:
            return None
        if rank == 3:
            fns = tuple(st.fns)
        last = rank
    return fns


def runner(plan, staged, csr, spec, work, xs, vs, f, dt, nodes):
    """``Plan.compiled_chunk`` for a plan that may qualify: the runner, or
    None.  ``staged``: the plan takes the staged spring derivative;
    ``csr``: its one-pass kernel's spring record (None where it has none)."""
    fns = field_functions(plan.forces)
    if fns is None or plan.radius is not None or plan.wrap is not None:
        return None
    if fns and not _field_loops_pay(plan, fns, spec[0]):
        return None
    ty = plan.dtype.type
    sp = plan.springs
    pins = plan.pins if plan.pins is not None else np.zeros(0, np.int64)
    staged = staged or (bool(fns) and sp is not None)
    if csr is None:
        csr = (np.zeros(plan.n + 1, np.int64), np.zeros(0, np.int32), np.zeros(0, plan.dtype),
               np.zeros(0, np.uint8), np.zeros(0, plan.dtype), np.zeros(0, plan.dtype))
    if sp is not None and staged:
        csr = (sp.ptr, sp.other, sp.rest_inc, sp.cls, sp.ks_t, sp.kd_t)
    arrays = _staged_arrays(plan, staged, csr[1].dtype)
    present = (plan.gravity is not None, sp is not None)
    scene = (plan.mass, plan.inv_mass, plan.grav_drag_record, csr, pins.astype(np.int64),
             plan.planes_record, plan.v_rest(dt), staged and not fns, arrays, present)
    par = kstep.copies(plan.n, sp.count if sp is not None else 0)
    ff = kuserfn.field_adder(fns, par[-1]) if fns else None
    c = None if nodes is None else np.array(nodes, np.float64)
    if spec[0] == kadapt.ADAPTIVE:  # planes: contact events (Plan.contacts)
        return kadapt.runner(spec, work, par, scene, xs, vs, f, plan.planes is not None, ff, c)
    reuse = not (plan.velocity_dependent or plan.planes is not None)
    return kstep.runner(spec, work, par, scene, xs, vs, f, ty(dt), ty(spec[5] * dt), reuse,
                        ff, c)


def _field_loops_pay(plan, fns, kind):
    """Whether a scene with force fields runs its chunks compiled now
    (:data:`FIELD_COMPILE_AFTER`)."""
    key = (fns, kind, plan.dtype.str)
    if key in _FIELD_LOOPS:
        return True
    stage = next(st for st in plan.forces if isinstance(st, FieldsStage))
    if stage.python_evals < FIELD_COMPILE_AFTER:
        return False
    if len(_FIELD_LOOPS) >= _FIELD_LOOPS_MAX:
        _FIELD_LOOPS.clear()
    _FIELD_LOOPS.add(key)
    return True


def _staged_arrays(plan, staged, idx):
    # The staged derivative's arrays where it runs; else empty ones of the
    # same types (fs alone is (3, M): not made where it is not used).
    sp = plan.springs
    if staged and sp is not None:
        return (sp.a, sp.b, sp.ks, sp.kd, sp.rest, sp.fs, sp.ptr, sp.spring, sp.sign)
    i, z = np.zeros(0, idx), np.zeros(0, plan.dtype)
    return (i, i, z, z, z, np.zeros((3, 0), plan.dtype), np.zeros(1, np.int64), i, z)
