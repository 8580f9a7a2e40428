"""Compiled fixed-step loops: a whole chunk of steps of a coupled spring
scene in one call.

For scenes whose derivative is the one-pass kernel
(``forces.derivative_springs``: gravity, drag, springs; no force field, no
pair force, nothing that reads t), with or without pins and point-plane
collisions, a chunk of fixed steps of a tableau method (``rk4``,
``midpoint``), of the Euler update (``euler``, ``symplectic_euler``) or of
velocity Verlet runs here with no Python per step or per stage.  Each loop
calls the same kernels, with the same arguments, in the same order as the
Python-driven path (``methods.base.Method.advance``): the bits are the same.

``par`` (:func:`copies`) says per kernel called whether its parallel copy
runs (its particle loops are ``prange``; a parallel dispatcher called from
this serial driver still launches its threads) or its serial one: the copy
the Python-driven path picks for the same scene.  Bits do not depend on it.

``scene`` is the record ``(mass, inv_mass, grav_drag, springs, pins,
planes, v_rest, staged, spring_arrays, (gravity, springs present))`` the
Plan builds
(``Plan.compiled_chunk``): the arguments of ``derivative_springs`` and
``collisions.planes``, ``pins`` (P,) int64 (empty without pins), and where
the plan takes the staged derivative (``plan.STAGED_SPRINGS``: each spring
once) ``staged`` True and ``spring_arrays = (a, b, ks, kd, rest, fs, ptr,
spring, sign)`` of the springs' set (always, for a scene with force
fields).  Empty planes or pins launch nothing.

A loop with force fields takes a user's function: its copies here
(:data:`FIELDS`) are compiled without Numba's disk cache (its type differs
in every process; a cache would only grow, and would keep the user's
function in its index).  A field that raises ends the loop at once; ``prog[0]``
then holds the steps the call finished, and ``xs, vs`` are those of the last
of them (each step writes them only after its last force evaluation), as
the Python path leaves them.
"""

import numpy as np

from .._jit import jit, prange, twin
from . import collisions as _kc
from . import forces as _kf
from . import fused as _kfused
from . import rk as _krk
from ._lanes import csr_gather, drag_lane, scale3, weight
from .userfn import uncached

#: Kind codes of the loops (the method object names its kind).
TABLEAU = 0
UPDATE = 1
VERLET = 2

# Module-level names for the copies, so that the drivers can call them.
_deriv_s = _kf.derivative_springs.serial
_deriv_p = _kf.derivative_springs.parallel
_combine_s = _krk.combine.serial
_combine_p = _krk.combine.parallel
_planes_s = _kc.planes.serial
_planes_p = _kc.planes.parallel
_update_s = _kfused.explicit_update.serial
_update_p = _kfused.explicit_update.parallel
_drift_s = _krk.verlet_drift_to.serial
_drift_p = _krk.verlet_drift_to.parallel
_commit_s = _krk.verlet_commit.serial
_commit_p = _krk.verlet_commit.parallel
_clear_s = _kf.clear.serial
_clear_p = _kf.clear.parallel
_gravity_s = _kf.gravity.serial
_gravity_p = _kf.gravity.parallel
_drag_s = _kf.drag.serial
_drag_p = _kf.drag.parallel
_sgather_s = _kf.spring_gather.serial
_sgather_p = _kf.spring_gather.parallel
_accel_s = _kf.accel.serial
_accel_p = _kf.accel.parallel


# The crossover of spring_gather, the kernel it stands for (default).
@twin
def gather_accel(vs, mass, inv_mass, grav_drag, fs, ptr, spring, sign, f, a):
    """The staged derivative after ``forces.spring_forces``, in one pass:
    ``f = 0 + m g (- k v) + sum_k sign_k fs[:, spring_k]``, ``a = f *
    inv_mass``: the operations of ``clear``, ``gravity``, ``drag``,
    ``spring_gather`` and ``accel`` in that order (without gravity the record
    holds zeros: ``0 + m 0`` is the cleared 0), so the same bits.  Each
    particle writes only its own column."""
    gx, gy, gz, k, drag = grav_drag
    zero = k - k
    for i in prange(f.shape[1]):
        wx, wy, wz = weight(mass[i], gx, gy, gz)
        sx, sy, sz = drag_lane(zero + wx, zero + wy, zero + wz, k, drag,
                               vs[0, i], vs[1, i], vs[2, i])
        sx, sy, sz = csr_gather(sx, sy, sz, i, ptr, spring, sign, fs)
        f[0, i] = sx
        f[1, i] = sy
        f[2, i] = sz
        a[0, i], a[1, i], a[2, i] = scale3(sx, sy, sz, inv_mass[i])


_springs_s = _kf.spring_forces.serial
_springs_p = _kf.spring_forces.parallel
_gather_s = gather_accel.serial
_gather_p = gather_accel.parallel


#: The kernels :func:`copies` decides for, in the order of ``par``.
_PAR = ("derivative", "spring_forces", "gather", "combine", "planes", "update", "verlet",
        "clear", "gravity", "drag", "spring_gather", "accel", "field")


def copies(n, m):
    """``par`` for ``n`` particles and ``m`` springs: per kernel (``_PAR``
    order) whether its ``pick`` (which the Python path calls, and which
    ``_jit.FORCE`` overrides) takes the parallel copy."""
    twins = (_kf.derivative_springs, _kf.spring_forces, gather_accel, _krk.combine, _kc.planes,
             _kfused.explicit_update, _krk.verlet_drift_to, _kf.clear, _kf.gravity, _kf.drag,
             _kf.spring_gather, _kf.accel, _kf.field)
    sizes = (n, m, n, n, n, n, n, n, n, n, n, n, n)
    return tuple(t.pick(k) is t.parallel for t, k in zip(twins, sizes))


@jit
def _staged(par, xs, vs, scene, f, acc):
    """``plan.derivative_stages`` of gravity, drag and springs: each spring
    once (``spring_forces``), then :func:`gather_accel`."""
    mass, inv_mass, grav_drag = scene[0], scene[1], scene[2]
    a, b, ks, kd, rest, fs, ptr, spring, sign = scene[8]
    if par[1]:
        _springs_p(xs, vs, a, b, ks, kd, rest, fs)
    else:
        _springs_s(xs, vs, a, b, ks, kd, rest, fs)
    if par[2]:
        _gather_p(vs, mass, inv_mass, grav_drag, fs, ptr, spring, sign, f, acc)
    else:
        _gather_s(vs, mass, inv_mass, grav_drag, fs, ptr, spring, sign, f, acc)


@jit
def _field_stages(par, xs, vs, t, scene, ff, f, acc):
    """``plan.derivative_stages`` of a scene with force fields: ``clear``,
    ``gravity``, ``drag``, ``spring_forces`` + ``spring_gather`` (those
    present, in stage order), the fields ``ff(xs, vs, t, f)``, ``accel``."""
    mass, inv_mass, grav_drag = scene[0], scene[1], scene[2]
    gx, gy, gz, k, drag = grav_drag
    has_gravity, has_springs = scene[9]
    if par[7]:
        _clear_p(f)
    else:
        _clear_s(f)
    if has_gravity:
        if par[8]:
            _gravity_p(mass, gx, gy, gz, f)
        else:
            _gravity_s(mass, gx, gy, gz, f)
    if drag:
        if par[9]:
            _drag_p(vs, k, f)
        else:
            _drag_s(vs, k, f)
    if has_springs:
        a, b, ks, kd, rest, fs, ptr, spring, sign = scene[8]
        if par[1]:
            _springs_p(xs, vs, a, b, ks, kd, rest, fs)
        else:
            _springs_s(xs, vs, a, b, ks, kd, rest, fs)
        if par[10]:
            _sgather_p(fs, ptr, spring, sign, f)
        else:
            _sgather_s(fs, ptr, spring, sign, f)
    ff(xs, vs, t, f)
    if par[11]:
        _accel_p(f, inv_mass, acc)
    else:
        _accel_s(f, inv_mass, acc)


@jit
def _derivative(par, xs, vs, t, scene, ff, f, a):
    """``plan.derivative`` at time ``t`` [s]: the one-pass kernel, or the
    staged one where the plan takes it (``ff`` None: no force field; Numba
    drops the other branch), else :func:`_field_stages`; ``a = f / m``."""
    if ff is not None:
        _field_stages(par, xs, vs, t, scene, ff, f, a)
        return
    if scene[7]:
        _staged(par, xs, vs, scene, f, a)
        return
    mass, inv_mass, grav_drag, springs = scene[0], scene[1], scene[2], scene[3]
    if par[0]:
        _deriv_p(xs, vs, mass, inv_mass, grav_drag, springs, f, a)
    else:
        _deriv_s(xs, vs, mass, inv_mass, grav_drag, springs, f, a)


@jit
def _pins(vs, scene):
    """``plan.before_step``: pinned particles' velocities to 0."""
    pins = scene[4]
    for p in range(pins.shape[0]):
        i = pins[p]
        vs[0, i] = 0
        vs[1, i] = 0
        vs[2, i] = 0


@jit
def _after(par, xs, vs, scene, drift):
    """``plan.after_step`` on the point path: every plane, when any."""
    planes = scene[5]
    if planes[0].shape[0] == 0:
        return
    if par[4]:
        _planes_p(xs, vs, scene[1], planes, scene[6], drift)
    else:
        _planes_s(xs, vs, scene[1], planes, scene[6], drift)


@jit
def _combine(par, y0f, h, kf, coef, nk, yf):
    if par[3]:
        _combine_p(y0f, h, kf, coef, nk, yf)
    else:
        _combine_s(y0f, h, kf, coef, nk, yf)


@jit
def _copy_rows(src, dst, lo):
    """``dst[lo + d] = src[d]`` for d < 3: the exact copies of pack/unpack."""
    for d in range(3):
        for i in range(src.shape[1]):
            dst[lo + d, i] = src[d, i]


@jit
def _stage(par, y, k, i, t, scene, ff, f):
    """``system.rhs(t, y, k[i])``: ``k[i][:3] = v``, ``k[i][3:] = a``."""
    ki = k[i]
    for d in range(3):
        for j in range(y.shape[1]):
            ki[d, j] = y[3 + d, j]
    _derivative(par, y[:3], y[3:], t, scene, ff, f, ki[3:])


@jit
def tableau_chunk(par, steps, xs, vs, f, y0, y, k, A, b, used, h, scene, drift, ff, clock,
                  c, prog):
    """``steps`` steps of an explicit Runge-Kutta tableau (``ExplicitRK.step``
    between ``before_step`` and ``after_step``).

    xs, vs (3, N) in/out; f (3, N) the force accumulator; y0, y (6, N) and
    k (S, 6, N): the method's work arrays (C-contiguous); A (S, S), b (S,)
    in the dtype; ``used`` the stages evaluated; h the step [s] and
    ``drift`` the plane contact drift [s], in the dtype; ``ff`` the force
    fields (None: none); ``clock = (t0, dt, first)``: step ``j`` of this
    call starts at ``t0 + (first + j) dt`` [s] (float64), its stage ``i``
    at ``+ c[i] dt``; ``prog`` (1,) int64: the steps finished so far.
    """
    y0f = y0.reshape(-1)
    yf = y.reshape(-1)
    kf = k.reshape(k.shape[0], -1)
    t0, dt, first = clock
    for j in range(steps):
        t = t0 + (first + j) * dt
        _pins(vs, scene)
        _copy_rows(xs, y0, 0)
        _copy_rows(vs, y0, 3)
        for i in range(used):
            if i == 0:
                _stage(par, y0, k, 0, t, scene, ff, f)
            else:
                _combine(par, y0f, h, kf, A[i], i, yf)
                _stage(par, y, k, i, t + c[i] * dt, scene, ff, f)
        _combine(par, y0f, h, kf, b, used, yf)
        _copy_rows(y[:3], xs, 0)
        _copy_rows(y[3:], vs, 0)
        _after(par, xs, vs, scene, drift)
        prog[0] = j + 1


@jit
def update_chunk(par, steps, xs, vs, f, a, h, symplectic, scene, ff, clock, prog):
    """``steps`` steps of forward (``symplectic`` False) or symplectic Euler
    on coupled particles: the derivative, then ``fused.explicit_update``
    (the update and the planes in one pass), as ``Method._update_step``;
    ``ff``, ``clock``, ``prog`` as in :func:`tableau_chunk`."""
    X, Y, Z = xs[0], xs[1], xs[2]
    VX, VY, VZ = vs[0], vs[1], vs[2]
    t0, dt, first = clock
    for j in range(steps):
        _pins(vs, scene)
        _derivative(par, xs, vs, t0 + (first + j) * dt, scene, ff, f, a)
        if par[5]:
            _update_p(X, Y, Z, VX, VY, VZ, a[0], a[1], a[2], scene[1], scene[5], scene[6], h,
                      symplectic)
        else:
            _update_s(X, Y, Z, VX, VY, VZ, a[0], a[1], a[2], scene[1], scene[5], scene[6], h,
                      symplectic)
        prog[0] = j + 1


@jit
def verlet_chunk(par, steps, fresh, reuse, xs, vs, f, a, x1, vh, vp, h, scene, drift, ff, clock,
                 prog):
    """``steps`` steps of velocity Verlet (``Verlet.step``): ``fresh`` says
    whether ``a`` holds a(x0) of the first step; after each step ``a`` is
    the next a0 when ``reuse``.  Returns the flag after the last step.
    ``ff``, ``clock``, ``prog`` as in :func:`tableau_chunk`."""
    t0, dt, first = clock
    for j in range(steps):
        t = t0 + (first + j) * dt
        _pins(vs, scene)
        if not fresh:
            _derivative(par, xs, vs, t, scene, ff, f, a)
        if par[6]:
            _drift_p(xs, vs, a, h, x1, vh, vp)
        else:
            _drift_s(xs, vs, a, h, x1, vh, vp)
        _derivative(par, x1, vp, t + dt, scene, ff, f, a)
        if par[6]:
            _commit_p(xs, vs, x1, vh, a, h)
        else:
            _commit_s(xs, vs, x1, vh, a, h)
        fresh = reuse
        _after(par, xs, vs, scene, drift)
        prog[0] = j + 1
    return fresh


#: The loops with force fields (``userfn.uncached`` copies; see the module's notes).
FIELDS = uncached(("_field_stages", "_derivative", "_stage", "tableau_chunk", "update_chunk",
                   "verlet_chunk"), globals(), inline=("_field_stages", "_derivative", "_stage"))


def runner(spec, work, par, scene, xs, vs, f, h, drift, reuse, ff=None, c=None):
    """``run(steps, fresh, t0, first) -> fresh``: the loop of ``spec``'s kind
    on these arrays (``Plan.compiled_chunk`` builds the arguments once per
    call of the method's driver); step ``first`` of the method's call starts
    at ``t0 + first dt``.  ``reuse``: Verlet's a(x1) is the next step's a0
    (no force reads v, no plane moves x).  ``ff``: the force fields
    (``userfn.field_adder``), None without; ``c`` (S,) float64 the tableau's
    nodes.  ``run.done()``: the steps the last call finished (after an
    exception, where the state stands)."""
    kind, A, b, used, symplectic, _ = spec
    prog = np.zeros(1, np.int64)
    dt = float(h)
    loops = FIELDS if ff is not None else globals()
    c = np.zeros(max(used, 1)) if c is None else np.ascontiguousarray(c, np.float64)
    if kind == TABLEAU:
        y0, y, k = work
        tableau = loops["tableau_chunk"] if ff is not None else None

        def run(steps, fresh, t0, first):
            prog[0] = 0
            loop = tableau if tableau is not None else tableau_chunk  # monkeypatchable
            loop(par, steps, xs, vs, f, y0, y, k, A, b, used, h, scene, drift, ff,
                 (float(t0), dt, int(first)), c, prog)
            return fresh
    elif kind == UPDATE:
        (a,) = work
        update = loops["update_chunk"]

        def run(steps, fresh, t0, first):
            prog[0] = 0
            update(par, steps, xs, vs, f, a, h, symplectic, scene, ff,
                   (float(t0), dt, int(first)), prog)
            return fresh
    else:
        a, x1, vh, vp = work
        verlet = loops["verlet_chunk"]

        def run(steps, fresh, t0, first):
            prog[0] = 0
            return verlet(par, steps, fresh, reuse, xs, vs, f, a, x1, vh, vp, h, scene, drift,
                          ff, (float(t0), dt, int(first)), prog)
    run.done = lambda: int(prog[0])
    return run
