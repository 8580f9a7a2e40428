"""Stable time-step estimates (docs/numerics.md, "Stable time steps").

The stiffest spring mode has angular frequency ``omega_max``, bounded by
Gershgorin on ``M^-1/2 K M^-1/2``:

    omega_max^2 <= max_i sum_{springs s at i} ks_s (w_i + sqrt(w_i w_j)),

with ``w = 1/m`` (0 for pinned particles); for a uniform chain this is
``omega_max = 2 sqrt(ks/m)``.  Damping enters as a rate ``c`` [1/s]: drag
``k * max w`` plus the same Gershgorin bound with ``kd`` for spring damping.

Each method has a stability limit on the imaginary axis ``y_I`` (an undamped
oscillator is stable for ``omega dt < y_I``) and on the negative real axis
``y_R`` (pure damping is stable for ``c dt < y_R``).  The estimate is

    stable_dt = min(y_I / omega_max, y_R / c),

where a term without its rate (no springs, no damping) drops out, so a scene
without springs or drag has no limit (``inf``).  Methods with ``y_I = 0``
(forward Euler, explicit midpoint) are unstable on any undamped spring: their
estimate comes from the damping of the stiffest mode (``c / omega^2`` for
Euler, ``(4 c / omega^4)^(1/3)`` for midpoint, small-damping expansions of
``|R(h lambda)| < 1``), and is 0 when the springs are undamped.
``implicit_euler`` has no limit.  For ``rk45`` the value is the limit of its
fifth-order step (Dormand-Prince: ``y_I ~ 1.0``, ``y_R ~ 3.31``), for
``dop853`` of its eighth-order step (``y_I ~ 5.96``, ``y_R ~ 6.39``); their
controllers choose their own steps, so no warning is given for them.
A drift-kick composition (``pefrl``) declares its ``composition`` and its
limits are computed from it (``_composition_limits``: ``y_I ~ 2.99``,
``y_R ~ 2.34`` for PEFRL).

Force fields are not part of the estimate (their stiffness is unknown).
Each method object carries its limits (``stability_limits``) or its Butcher
tableau (``butcher``): the explicit Runge-Kutta limits are computed from it,
``R(z) = 1 + z b^T (I - z A)^-1 1``, and so is the small-damping bound of a
method with ``y_I = 0``: with ``|R(iy)|^2 = 1 + a y^p + ...``, a mode of
rate ``c`` and frequency ``omega`` is stable for ``h < (c / (a omega^p))^(1/(p-1))``.
This module imports no method module: the method object is passed in.
"""

import math

import numpy as np

__all__ = ["limits", "analysis", "stable_dt", "explain", "alternatives"]

_LIMITS: dict = {}


def _R(A, b):
    s = len(b)
    Am = np.zeros((s, s))
    for i, row in enumerate(A):
        Am[i, :len(row)] = row
    bv = np.array(b, float)
    one = np.ones(s)

    def R(z):
        return 1 + z * bv @ np.linalg.solve(np.eye(s) - z * Am, one)

    return R


def _first_exit(ok):
    """The first ``y > 0`` at which ``ok(y)`` fails (a scan of [0, 10] in
    steps of 1e-3, then bisection); 10 when it never fails there, 0 when it
    fails below 1e-2."""
    grid = np.arange(1, 10001) * 1e-3
    lo = 0.0
    for y in grid:
        if not ok(y):
            hi = y
            break
        lo = y
    else:
        return lo
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return round(float(lo), 9) if lo >= 1e-2 else 0.0


def _rk_limits(A, b):
    R = _R(A, b)

    def first_exit(direction):
        return _first_exit(lambda y: abs(R(direction * y)) <= 1 + 1e-12)

    return first_exit(1j), first_exit(-1.0)


def _composition_limits(drifts, kicks):
    """``(y_I, y_R)`` of a drift-kick composition (``x += d_i h v``, then
    ``v += k_i h a``, in turn; docs/numerics.md).  On ``x'' = -omega^2 x``,
    in the variables ``(x, v / omega)`` and with ``y = omega h``, a drift is
    ``[[1, d y], [0, 1]]`` and a kick ``[[1, 0], [-k y, 1]]``; their product
    ``M`` has determinant 1, so the step is stable while ``|tr M| <= 2``.
    Under pure damping ``v' = -c v`` (``y = c h``) each kick multiplies v by
    ``1 - k y``: stable while ``|prod (1 - k_i y)| <= 1``."""

    def trace(y):
        m = np.eye(2)
        for i, d in enumerate(drifts):
            m = np.array([[1.0, d * y], [0.0, 1.0]]) @ m
            if i < len(kicks):
                m = np.array([[1.0, 0.0], [-kicks[i] * y, 1.0]]) @ m
        return float(np.trace(m))

    def damping(y):
        return float(np.prod([1.0 - k * y for k in kicks]))

    return (_first_exit(lambda y: abs(trace(y)) <= 2 + 1e-12),
            _first_exit(lambda y: abs(damping(y)) <= 1 + 1e-12))


def _imag_growth(A, b):
    """``(p, 1/a)`` of ``|R(iy)|^2 = 1 + a y^p + ...`` for an explicit RK
    tableau: the first non-zero coefficient above 1 of the polynomial
    ``|R(iy)|^2``, ``R(z) = sum_k g_k z^k``, ``g_k = b^T A^(k-1) 1``."""
    s = len(b)
    Am = np.zeros((s, s))
    for i, row in enumerate(A):
        Am[i, :len(row)] = row
    g = [1.0]
    v = np.ones(s)
    for _ in range(s):
        g.append(float(np.dot(b, v)))
        v = Am @ v
    for p in range(2, 2 * s + 1, 2):
        a = sum(g[j] * g[p - j] * (-1) ** ((j - (p - j)) // 2 % 2)
                for j in range(p + 1) if j < len(g) and p - j < len(g))
        if a != 0:
            return p, 1.0 / a
    return None


def _from_tableau(method, what):
    A, b = method.butcher
    key = (what, tuple(tuple(r) for r in A), tuple(b))
    got = _LIMITS.get(key)
    if got is None:
        got = _LIMITS[key] = _rk_limits(A, b) if what == "limits" else _imag_growth(A, b)
    return got


def limits(method):
    """``(y_I, y_R)``: the stability limits of the method object ``method``
    on the imaginary and negative real axes (``inf`` for no limit): its
    ``stability_limits``, or computed from its drift-kick ``composition``
    or its Butcher tableau."""
    if method.stability_limits is not None:
        return method.stability_limits
    comp = method.composition
    if comp is not None:
        key = ("composition", tuple(comp[0]), tuple(comp[1]))
        got = _LIMITS.get(key)
        if got is None:
            got = _LIMITS[key] = _composition_limits(*comp)
        return got
    return _from_tableau(method, "limits")


class Analysis:
    """The stiffness of one plan: ``omega`` [rad/s], damping rate ``c``
    [1/s], and where the stiffest mode sits (``particle``, ``spring``),
    from the stiffness of each force stage (``Stage.stiffness``)."""

    def __init__(self, plan):
        w = np.asarray(plan.inv_mass, np.float64)
        n = w.shape[0]
        self.omega = 0.0
        self.rate = 0.0
        self.particle = self.spring = self.ks = self.kd = None
        self.causes = []
        rows = rows_x = None
        self.rate_x = 0.0  # the part of omega and c from explicit-only stages
        stages = list(plan.forces) if n else []
        parts = [st.stiffness(w, plan.mass) for st in stages]
        for st, part in zip(stages, parts):
            if part is None:
                continue
            self.rate += part.rate
            if part.rows is not None:
                rows = part.rows if rows is None else rows + part.rows
            if not st.implicit:
                self.rate_x += part.rate
                if part.rows is not None:
                    rows_x = part.rows if rows_x is None else rows_x + part.rows
            if part.detail is not None:
                self.__dict__.update(part.detail)
        if rows is not None:
            self.omega = math.sqrt(max(float(rows.max()), 0.0))
        self.omega_x = 0.0 if rows_x is None else math.sqrt(max(float(rows_x.max()), 0.0))
        # What sets omega first, then the others in stage order.
        named = [p for p in parts if p is not None and p.cause is not None]
        self.causes = ([p.cause for p in named if p.rows is not None]
                       + [p.cause for p in named if p.rows is None])

    @property
    def c(self):
        """The damping rate [1/s]: drag and spring damping, summed."""
        return self.rate

    def stable_dt(self, method):
        out = math.inf
        if method.explicit_limits is not None:
            # The forces the method takes explicitly bound its step alone.
            xI, xR = method.explicit_limits
            if self.omega_x > 0:
                out = min(out, xI / self.omega_x)
            if self.rate_x > 0:
                out = min(out, xR / self.rate_x)
        yI, yR = limits(method)
        if math.isinf(yI) and math.isinf(yR):
            return float(out)
        om, c = self.omega, self.c
        if om > 0:
            if yI > 0:
                out = min(out, yI / om)
            else:
                # Unstable on the imaginary axis: the bound from the damping
                # (c / omega^2 for Euler, (4 c / omega^4)^(1/3) for midpoint).
                p, inv_a = _from_tableau(method, "growth")
                out = min(out, (inv_a * c / om**p) ** (1 / (p - 1)))
        if c > 0:
            out = min(out, yR / c)
        return float(out)


def analysis(plan):
    """The plan's :class:`Analysis`, computed once per plan (a plan is rebuilt
    whenever its scene changes)."""
    got = plan.cache.get("stability")
    if got is None:
        got = plan.cache["stability"] = Analysis(plan)
    return got


def stable_dt(plan, method):
    """The stable-step estimate [s] of the method object ``method`` for ``plan``."""
    return analysis(plan).stable_dt(method)


def explain(plan, method, dt, others=()):
    """A sentence on the likely cause of a blow-up of ``method`` (a method
    object) with step ``dt`` [s] (None: adaptive) and its fix.

    ``others``: ``(name, stable_dt)`` of the other fixed-step methods the
    fix may name (the caller asks each registered method through the system
    protocol; this module knows no method): those with a positive estimate
    are named with it (:func:`alternatives`)."""
    an = analysis(plan)
    sdt = an.stable_dt(method)
    parts = an.causes
    cause = "; ".join(parts) if parts else "no springs or drag limit the step"
    if dt is None:
        where = ""
    elif math.isinf(sdt):
        where = f" dt = {dt:g} s has no stability limit from springs or drag for {method.name};"
    elif sdt == 0:
        where = (f" {method.name} is unstable for any dt on undamped springs "
                 f"(stable_dt = 0);")
    else:
        where = (f" dt = {dt:g} s is {dt / sdt:.3g} times scene.stable_dt({method.name!r}) = "
                 f"{sdt:.4g} s;")
    other = alternatives(others)
    if 0 < sdt < math.inf:
        fix = f"Fix: a smaller dt, e.g. dt = {0.5 * sdt:.3g} s (half the estimate)"
        fix += f", or {other}." if other else "."
    elif sdt == 0 and other:
        fix = f"Fix: {other}."
    else:
        fix = "Fix: a smaller dt" + (f", or {other}." if other else ".")
    return f"Likely cause: {cause};{where} {fix}"


def alternatives(others):
    """The methods that would work, as a phrase: ``use method="a" or
    method="b" with dt <= 0.0031 s, method="c" with dt <= ... s (their
    stable_dt), or method="d" (no step limit from springs or drag)`` from
    ``(name, stable_dt)`` pairs; a method with estimate 0 (unstable at any dt)
    is left out, methods whose estimates agree to 2 digits (rounded down, so
    the dt named is never above the estimate) are named together, the
    largest estimate first and the unlimited last.  "" when none is left."""
    groups: dict = {}
    for name, sdt in others:
        if sdt is None or not sdt > 0:
            continue
        key = "inf" if math.isinf(sdt) else f"{_down2(sdt):.2g}"
        groups.setdefault(key, (sdt, []))[1].append(f'method="{name}"')
    if not groups:
        return ""
    ranked = sorted(groups.items(), key=lambda kv: (math.isinf(kv[1][0]), -kv[1][0]))
    phrases = []
    for key, (sdt, names) in ranked:
        who = " or ".join(names)
        phrases.append(f"{who} (no step limit from springs or drag)" if key == "inf"
                       else f"{who} with dt <= {key} s")
    limited = [p for (key, _), p in zip(ranked, phrases) if key != "inf"]
    if limited:
        phrases[len(limited) - 1] += " (their stable_dt)"
    if len(phrases) > 1:
        phrases[-1] = "or " + phrases[-1]
    return "use " + ", ".join(phrases)


def _down2(x):
    """``x`` > 0 rounded down to 2 significant digits."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.floor(x / scale * (1 + 1e-12)) * scale
