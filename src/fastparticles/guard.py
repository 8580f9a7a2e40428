"""Blow-up detection over one call: snapshot, reference scale, judge, message.

The guard never steps: the stepping driver (``methods.base``) takes the
steps, asks the guard when to check (:meth:`Guard.chunk`) and tells it what
was done (:meth:`Guard.after`); for the time-fused path it asks for the
snapshot or the analytic bounds (:meth:`Guard.free_begin`), the plan runs
the launch, and the guard judges its result.  A failed check puts the state
back to the last check that passed (x, v, t and the adaptive step of that
check) and raises :class:`~fastparticles.InstabilityError`.

The guard talks to the stepped system only through the system protocol
(``methods.base``): ``reference_rates()``, ``stable_dt(method)``,
``explain(method, dt)`` and, for the fused path, ``free_bounds``.
"""

import math

import numpy as np

from .errors import InstabilityError
from .kernels import guard as kguard

__all__ = ["Guard", "CHECK_EVERY", "GROWTH"]

#: Default steps between blow-up checks (``check_every=`` of step and run).
CHECK_EVERY = 100
#: Growth factor over the call's reference scale that counts as a blow-up.
GROWTH = 1e6
#: A time-fused call of fewer steps skips its start scan while fewer than its
#: ``check_every`` steps have passed since the last scan (``free_begin``).
SHORT_CALL = 8


class Guard:
    """Blow-up detection over one call (``step``, ``run``, ``advance_to``).

    At the start it takes the call's reference scale and a snapshot of
    ``x, v`` (one pass, ``kernels.guard.scan_copy``); every ``every`` steps
    and at the end it scans the state (``kernels.guard.scan``).  A check
    fails when some value is NaN or inf, or when

        max|v| > GROWTH * V,   V = max|v0| + |g| T + (omega_max + 1/T) max|x0|,
        max|x| > GROWTH * X,   X = max|x0| + V T

    (``T``: the call's span [s]; ``omega_max``: the stiffest spring's
    frequency, ``stability``; a zero scale disables its test): growth
    relative to the call's start, not a fixed magnitude.  On failure the
    state goes back to the snapshot, the last check that passed, and
    :class:`InstabilityError` says where and why.  A passed check that is not
    the last takes a new snapshot.

    Cost: the snapshot is two (3, N) scratch arrays (``State.work``,
    ``guard.x``/``guard.v``: 6 values per particle, as much as x and v);
    per call one pass that reads x, v and writes the snapshot, one that
    reads x, v at the end, and per intermediate check one read and one copy.
    Time-fused calls that provably cannot blow up (independent particles
    below the drag limit, :meth:`free_begin`) cost nothing: no snapshot, no
    scan, only analytic bounds carried from the last scan.  Values written
    into ``scene.x``/``scene.v`` views are seen by the next scanned call.

    Parameters
    ----------
    system : methods.base system
        What is stepped (a scene's ``ParticleSystem`` or tracers'
        ``FieldSystem``).
    state : State
    method : methods.base.Method
        The method stepping it (its name and ``adaptive`` flag go into the
        message).
    dt : float or None
        The fixed step [s]; None for an adaptive call.
    span, every
        The call's span [s] and the steps between checks.
    start : bool
        Take the start snapshot now (the fused path takes it slice by slice).
    """

    #: Particles per slice of the fused path (``Plan.free_run_guarded``): a
    #: slice's x, v, m, 1/m and snapshot (112 bytes per particle in float64,
    #: 1.75 MiB) stay in a core's 2 MiB L2 between the guard's passes and the
    #: kernel's.
    SLICE = 1 << 14

    def __init__(self, system, state, method, dt, span, every, start=True):
        self.system, self.state, self.method, self.dt = system, state, method, dt
        self.every = int(every)
        self.span = float(span)
        n = state.xs.shape[1]
        # The snapshot is allocated on first use: a time-fused call that
        # cannot blow up (free_begin) needs none.
        self.sx = self.sv = None
        if start:
            self._snapshot_arrays()
        self.out = state.work("guard.out", (kguard.blocks(n), 3), np.float64)
        self._scan = kguard.scan.pick(n)
        self._scan_copy = kguard.scan_copy.pick(n)
        self.steps = self.good = self.since = 0
        self.t_good, self.h_good = state.t, state.h
        self.vlim = self.xlim = None
        self._bounds = None  # free_begin's analytic bounds, for free_plain_done
        if start:
            self._start(*self._scan_copy(state.xs, state.vs, self.sx, self.sv, self.out))

    def _snapshot_arrays(self):
        if self.sx is None:
            st = self.state
            self.sx = st.work("guard.x", st.xs.shape)
            self.sv = st.work("guard.v", st.xs.shape)
        return self.sx, self.sv

    def _start(self, xmax, vmax, bad):
        """The reference scale from the state at the call's start."""
        state = self.state
        if bad:
            i = self._first_bad()
            raise InstabilityError(
                f"the state is non-finite at the start of the call (particle {i}, t = "
                f"{state.t!r} s): set finite x and v before stepping", step=0, good_step=None,
                t=state.t, particle=i)
        gmag, omega = self.system.reference_rates()
        T = self.span
        V = vmax + gmag * T + (omega + 1.0 / T) * xmax
        X = xmax + V * T
        self.vscale, self.xscale = V, X
        self.vlim = GROWTH * V if V > 0 else math.inf
        self.xlim = GROWTH * X if X > 0 else math.inf

    # -- the fixed-cadence checks -------------------------------------------
    def chunk(self, remaining):
        """Steps to take before the next check."""
        return min(remaining, self.every - self.since)

    def after(self, c):
        """``c`` more steps were taken; check when ``every`` are due."""
        self.steps += c
        self.since += c
        if self.since >= self.every:
            self._check(snapshot=True)

    def finish(self):
        """The call ends: check what the last check has not seen."""
        if self.since:
            self._check(snapshot=False)

    def _first_bad(self):
        st = self.state
        ok = np.isfinite(st.xs).all(axis=0) & np.isfinite(st.vs).all(axis=0)
        return int(np.argmin(ok))

    # -- the time-fused path --------------------------------------------------
    def free_begin(self, c):
        """Before ``c`` time-fused steps (independent particles): None when
        they provably cannot blow up (the plain launch then needs no
        snapshot; see :meth:`_bounds_if_safe`), else the work arrays of the
        guarded launch, ``(sx, sv, out0, out1, slice)``.  The snapshot is
        the chunk's start, the last good state."""
        st = self.state
        n = st.xs.shape[1]
        self.good, self.t_good, self.h_good = self.steps, st.t, st.h
        if self.vlim is None and (st.scan_max is None or self.steps == 0):
            if st.scan_max is None or not self._short(c):
                # A read-only scan (no snapshot memory) to learn the maxima,
                # at the start of a call: values written into the scene.x /
                # scene.v views since the last call (NaN, or finite but
                # absurd) reach no setter, so the bounds carried in
                # State.scan_max cannot be trusted across calls.  Within a
                # call no one writes between chunks.  A bad start takes the
                # guarded path, which puts the state back and raises.
                # (Folding this scan into the plain kernel cannot work: its
                # blocks are stepped before the last block is read, and there
                # is no snapshot to go back to.)
                xmax, vmax, bad = self._scan(st.xs, st.vs, self.out)
                st.scan_max = None if bad else (xmax, vmax)
                st.unscanned = 0
        bounds = self._bounds_if_safe(c) if self.vlim is None else None
        if bounds is not None:
            self._bounds = bounds
            return None
        ns = max(1, -(-n // self.SLICE))
        sx, sv = self._snapshot_arrays()
        return (sx, sv, self.state.work("guard.out0", (ns, 3), np.float64),
                self.state.work("guard.out1", (ns, 3), np.float64), self.SLICE)

    def _short(self, c):
        """Whether this call may skip its start scan: it has fewer than
        ``SHORT_CALL`` steps and, with them, fewer than ``every`` steps pass
        since the last scan.  A scan costs about 6/14 of one fused step (it
        reads x and v; a step reads x, v, m, 1/m and writes x, v), so a scan
        per call of one step would make per-step calls 1.4x slower; skipped,
        values written into the views between short calls are still seen
        within ``every`` steps, the cadence of the checks inside a call."""
        calls_steps = round(self.span / self.dt)
        return calls_steps < SHORT_CALL and self.state.unscanned + c <= self.every

    def free_plain_done(self, c):
        """``c`` plain fused steps were taken (``free_begin`` said safe)."""
        self.state.scan_max = self._bounds
        self.state.unscanned += c
        self.steps += c
        self.since = 0

    def free_guarded_done(self, c, result):
        """``c`` guarded fused steps were taken; ``result``: the launch's
        ``(xmax0, vmax0, bad0, xmax1, vmax1, bad1)``.  A bad start is put
        back and raised here, before the caller moves ``t``."""
        mx0, mv0, bad0, mx1, mv1, bad1 = result
        st = self.state
        st.scan_max = None if bad1 else (mx1, mv1)
        st.unscanned = 0
        if self.vlim is None:
            if bad0:  # the start was bad: put it back before saying so
                st.xs[...] = self.sx
                st.vs[...] = self.sv
            self._start(mx0, mv0, bad0)
        self.steps += c
        self.since = 0

    def free_judge(self, result):
        """Judge the state after a guarded fused chunk (``t`` at its end)."""
        self._judge(result[3], result[4], result[5], snapshot=False)

    def _bounds_if_safe(self, c):
        """Bounds ``(max|x|, max|v|)`` after ``c`` time-fused steps when they
        provably stay finite and bounded, else None.  Independent particles
        under gravity, drag and planes are linear and damped: ``|v|`` grows
        by at most ``|g| dt`` a step below the drag limit ``k dt / m <= 2``
        (``stable_dt``; restitution <= 1 and friction never add speed), and
        ``|x|`` by at most ``|v| dt`` (twice that for the contact and friction
        corrections).  From the last scan's maxima (``State.scan_max``, None
        after x or v are set; :meth:`free_begin` scans at the start of each
        call) such steps need no snapshot."""
        known = self.state.scan_max
        if known is None or not self.dt <= self.system.stable_dt(self.method):
            return None
        return self.system.free_bounds(known[0], known[1], c * self.dt)

    # -- judging ----------------------------------------------------------------
    def _check(self, snapshot):
        st = self.state
        self.since = 0
        self._judge(*self._scan(st.xs, st.vs, self.out), snapshot=snapshot)

    def _judge(self, xmax, vmax, bad, snapshot):
        st = self.state
        if not bad and xmax <= self.xlim and vmax <= self.vlim:
            if snapshot:
                np.copyto(self.sx, st.xs)
                np.copyto(self.sv, st.vs)
                self.good, self.t_good, self.h_good = self.steps, st.t, st.h
            return
        t_bad = st.t
        i, what = self._what(xmax, vmax, bad)
        self._restore()
        name = self.method.name
        step_dt = None if self.method.adaptive else self.dt
        msg = (f"{name}: the state {what} between step {self.good} and step "
               f"{self.steps} of this call (t = {self.t_good:.6g} .. {t_bad:.6g} s). "
               f"The scene is left at the last good state: step {self.good}, "
               f"t = {self.t_good!r} s. "
               + self.system.explain(self.method, step_dt))
        raise InstabilityError(msg, step=self.steps, good_step=self.good, t=self.t_good,
                               particle=i, stable_dt=self.system.stable_dt(self.method))

    def _what(self, xmax, vmax, bad):
        st = self.state
        if bad:
            i = self._first_bad()
            return i, f"became non-finite (NaN or inf; {bad} particle(s), first particle {i})"
        if vmax > self.vlim:
            i = int(np.argmax(np.abs(st.vs).max(axis=0)))
            return i, (f"grew without bound: max |v| = {vmax:.3g} m/s (particle {i}) is over "
                       f"{GROWTH:g} times the call's scale {self.vscale:.3g} m/s")
        i = int(np.argmax(np.abs(st.xs).max(axis=0)))
        return i, (f"grew without bound: max |x| = {xmax:.3g} m (particle {i}) is over "
                   f"{GROWTH:g} times the call's scale {self.xscale:.3g} m")

    def _restore(self):
        """Put the state back to the snapshot: x, v, and the t and adaptive
        step recorded with it (a restore, not a step)."""
        st = self.state
        st.xs[...] = self.sx
        st.vs[...] = self.sv
        st.scan_max = None
        st.t, st.h = self.t_good, self.h_good
