"""LAMMPS side of the interaction benchmarks, through LAMMPS's Python module.

Two workloads, each a function that builds the LAMMPS input, times the
``run`` command alone and returns plain numbers:

* :func:`run_lj` -- LAMMPS's own Lennard-Jones melt (the ``in.lj`` /
  ``in.melt`` input: fcc lattice at reduced density 0.8442, T = 3.0,
  ``lj/cut`` 2.5 sigma, skin 0.3 sigma, ``fix nve``, dt = 0.005 tau), with a
  choice of size, threads (``package omp``) and neighbour policy.
* :func:`run_granular` -- spheres settling under gravity in a box with
  ``pair_style gran/hooke`` and ``fix wall/gran hooke`` walls, parametrised
  in the contact model fastparticles plans (``kn * overlap - gn * vn``,
  Coulomb-limited tangential damping); :func:`gran_hooke_coeffs` is the
  conversion to LAMMPS's per-effective-mass damping coefficients.

:func:`lj_initial_state` and :func:`lj_trajectory` export LAMMPS's exact
initial state and its state after k steps (sorted by atom id, positions
unwrapped) so that a fastparticles test can start where LAMMPS starts and
compare trajectories.

Units: everything is LAMMPS ``units lj`` (mass m = 1, sigma = 1, epsilon =
1, tau = sigma * sqrt(m / epsilon); dt = 0.005 tau), which are the numbers
fastparticles uses with m = sigma = epsilon = 1.

The pip wheel ``lammps`` links ``libmpi.so.12`` from the ``mpich`` wheel,
which lands in ``<venv>/lib``, a directory the dynamic loader does not search.
:func:`load_lammps` loads that library first (``RTLD_GLOBAL``), so neither
``LD_LIBRARY_PATH`` nor an activated environment is needed.  Run from the
repository root as ``python -m bench.lammps_ref``.
"""

import ctypes
import os
import re
import sys
import tempfile
import time

import numpy as np

#: Neighbour-list policies: LAMMPS's shipped benchmark rebuilds every 20
#: steps without checking (fast, misses pairs that cross the skin); "exact"
#: checks every step and rebuilds once any atom moved half the skin, so no
#: pair inside the cut-off is ever missed.
POLICIES = {
    "shipped": "neigh_modify delay 0 every 20 check no",
    "exact": "neigh_modify delay 0 every 1 check yes",
}

#: The LJ melt's constants (LAMMPS ``bench/in.lj``, ``examples/melt``).
LJ = {"density": 0.8442, "temperature": 3.0, "seed": 87287, "cutoff": 2.5,
      "skin": 0.3, "dt": 0.005, "mass": 1.0, "epsilon": 1.0, "sigma": 1.0}

_lammps_class = None


def _preload_mpi():
    """Load MPICH's ``libmpi.so.12`` from the environment that holds the
    ``mpich`` wheel, so that ``liblammps.so`` finds its ``NEEDED`` entry."""
    for prefix in (sys.prefix, sys.base_prefix):
        path = os.path.join(prefix, "lib", "libmpi.so.12")
        if os.path.exists(path):
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            return path
    return None  # on the loader's path already, or LAMMPS built without MPI


def load_lammps():
    """The ``lammps.lammps`` class, with MPICH's runtime loaded first.

    Raises
    ------
    ImportError
        If the ``lammps`` package is not installed (``pip install
        '.[lammps]'``).
    """
    global _lammps_class
    if _lammps_class is None:
        _preload_mpi()
        from lammps import lammps
        _lammps_class = lammps
    return _lammps_class


def new_lammps(log=None):
    """A LAMMPS instance that prints nothing; ``log``: a file for its log."""
    cls = load_lammps()
    try:
        return cls(cmdargs=["-log", log or "none", "-screen", "none", "-nocite"])
    except OSError as e:
        if "libmpi" in str(e):
            raise ImportError(f"LAMMPS's wheel needs MPICH's runtime ({e}): "
                              f"pip install mpich (or '.[lammps]')") from e
        raise


def versions():
    """Versions of LAMMPS (its date stamp and the wheel) and MPICH."""
    from importlib.metadata import PackageNotFoundError, version
    L = new_lammps()
    try:
        out = {"lammps": L.version(), "OPENMP": L.has_package("OPENMP"),
               "GRANULAR": L.has_package("GRANULAR")}
    finally:
        L.close()
    for pkg in ("lammps", "mpich"):
        try:
            out[pkg + "_wheel"] = version(pkg)
        except PackageNotFoundError:
            out[pkg + "_wheel"] = None
    return out


def _check_threads(threads):
    if threads is not None and (not isinstance(threads, (int, np.integer))
                                or isinstance(threads, bool) or threads < 1):
        raise ValueError(f"threads must be None (plain styles) or an int >= 1 "
                         f"(package omp N), got {threads!r}")


def _accel(threads):
    """Commands that select the OPENMP styles with ``threads`` threads."""
    _check_threads(threads)
    if threads is None:
        return []
    return [f"package omp {int(threads)}", "suffix omp"]


def lj_commands(cells=20, policy="shipped", threads=None,
                temperature=LJ["temperature"], seed=LJ["seed"]):
    """The LJ melt input up to (not including) ``run``.

    Parameters
    ----------
    cells : int
        fcc unit cells per side; N = 4 * cells**3 atoms (20 -> 32,000).
    policy : {"shipped", "exact"}
        Neighbour-list rebuild policy, see :data:`POLICIES`.
    threads : int or None
        None: the plain styles; an int: ``package omp threads`` and the
        ``omp`` suffix.
    temperature : float
        Initial temperature [epsilon / k_B] of ``velocity create``.
    seed : int
        ``velocity create`` seed (``loop geom``: independent of processors).

    Returns
    -------
    list of str
    """
    if not isinstance(cells, (int, np.integer)) or cells < 2:
        raise ValueError(f"cells must be an int >= 2 (unit cells per side), got {cells!r}")
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {sorted(POLICIES)}, got {policy!r}")
    c = int(cells)
    return _accel(threads) + [
        "units lj",
        "atom_style atomic",
        f"lattice fcc {LJ['density']}",
        f"region box block 0 {c} 0 {c} 0 {c}",
        "create_box 1 box",
        "create_atoms 1 box",
        f"mass 1 {LJ['mass']}",
        f"velocity all create {temperature} {int(seed)} loop geom",
        f"pair_style lj/cut {LJ['cutoff']}",
        f"pair_coeff 1 1 {LJ['epsilon']} {LJ['sigma']} {LJ['cutoff']}",
        f"neighbor {LJ['skin']} bin",
        POLICIES[policy],
        "fix 1 all nve",
        f"timestep {LJ['dt']}",
        "thermo 0",
    ]


_SECTION = re.compile(r"^(\w+)\s*\|\s*[-\d.eE+]+\s*\|\s*[-\d.eE+]+\s*\|\s*[-\d.eE+]+"
                      r"\s*\|\s*[-\d.eE+]+\s*\|\s*([-\d.eE+]+)\s*$")


def parse_log(text):
    """LAMMPS's own numbers from the log of one ``run``.

    Returns
    -------
    dict
        ``loop_s`` (LAMMPS's "Loop time"), ``cpu_use`` (its CPU time over
        wall time, per thread), ``omp_threads``, ``fractions`` (section name ->
        fraction of the loop: Pair, Neigh, Comm, Modify, Output, Other),
        ``neighbor_builds`` and ``dangerous_builds`` where printed.
    """
    out = {"fractions": {}}
    m = re.search(r"Loop time of ([-\d.eE+]+) on (\d+) procs for (\d+) steps", text)
    if m:
        out["loop_s"] = float(m.group(1))
    m = re.search(r"([\d.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads", text)
    if m:
        out["cpu_use"] = float(m.group(1)) / 100.0
        out["omp_threads"] = int(m.group(3))
    for line in text.splitlines():
        s = _SECTION.match(line.strip())
        if s:
            out["fractions"][s.group(1)] = float(s.group(2)) / 100.0
        elif line.startswith("Other"):
            out["fractions"]["Other"] = float(line.split("|")[-1]) / 100.0
    for key, name in (("neighbor_builds", "Neighbor list builds"),
                      ("dangerous_builds", "Dangerous builds")):
        m = re.search(name + r"\s*=\s*(\d+)", text)
        if m:
            out[key] = int(m.group(1))
    return out


def _timed_runs(L, logdir, steps, repeats):
    """``run 0`` (setup: neighbour lists, first forces), then ``repeats``
    timed ``run steps pre no`` (no second setup), each logged apart."""
    # LAMMPS prints cumulative build counts: each run's own is a difference
    path = os.path.join(logdir, "setup.log")
    L.command(f"log {path}")
    L.command("run 0 post yes")
    L.command("log none")
    with open(path) as fh:
        before = parse_log(fh.read())
    runs = []
    for k in range(repeats):
        path = os.path.join(logdir, f"run{k}.log")
        L.command(f"log {path}")
        c = time.process_time()
        t = time.perf_counter()
        L.command(f"run {int(steps)} pre no post yes")
        wall = time.perf_counter() - t
        cpu = time.process_time() - c
        L.command("log none")
        with open(path) as fh:
            info = parse_log(fh.read())
        info["wall_s"] = wall
        info["cpu_s"] = cpu
        for key in ("neighbor_builds", "dangerous_builds"):
            if key in info and key in before:
                total = info[key]
                info[key] = total - before[key]
                before[key] = total
        runs.append(info)
    return runs


def _summary(runs, natoms, steps):
    best = min(runs, key=lambda r: r["wall_s"])
    return {"atoms": natoms, "steps": int(steps),
            "atom_steps_per_s": natoms * steps / best["wall_s"],
            "wall_s": [r["wall_s"] for r in runs],
            # CPU seconds of all threads of the fastest run: on a shared
            # machine the wall time also counts the time other jobs held
            # the cores; "cpu_use" is LAMMPS's own ratio of the two
            "cpu_s": best["cpu_s"], "cpu_use": best.get("cpu_use"),
            "loop_s": best.get("loop_s"), "fractions": best["fractions"],
            "neighbor_builds": best.get("neighbor_builds"),
            "dangerous_builds": best.get("dangerous_builds"),
            "omp_threads": best.get("omp_threads"),
            "load_1min": os.getloadavg()[0],
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}


def run_lj(cells=20, threads=None, policy="shipped", steps=100, repeats=1,
           temperature=LJ["temperature"]):
    """Time LAMMPS's LJ melt.

    Parameters
    ----------
    cells, threads, policy, temperature
        See :func:`lj_commands`.  LAMMPS's ``bench/in.lj`` itself starts at
        T = 1.44; ``examples/melt`` and the default here at 3.0.
    steps : int
        Steps per timed ``run`` (the LAMMPS benchmark's 100).
    repeats : int
        Timed runs, one after another on the same system; the fastest counts.

    Returns
    -------
    dict
        ``atom_steps_per_s`` (atoms * steps / wall time of the fastest
        ``run`` command, setup excluded), ``wall_s`` (every repeat),
        ``loop_s`` and ``fractions`` (LAMMPS's timing breakdown: Pair,
        Neigh, ... as fractions of its loop time), ``neighbor_builds`` and
        ``dangerous_builds`` (exact policy only) during that run, ``atoms``,
        ``steps``.
    """
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    if not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ValueError(f"repeats must be an int >= 1, got {repeats!r}")
    cmds = lj_commands(cells, policy, threads, temperature)
    L = new_lammps()
    try:
        L.commands_list(cmds)
        n = L.get_natoms()
        with tempfile.TemporaryDirectory(prefix="fp-lammps-") as d:
            runs = _timed_runs(L, d, steps, repeats)
    finally:
        L.close()
    out = _summary(runs, n, steps)
    out.update(cells=int(cells), threads=threads, policy=policy,
               temperature=temperature)
    return out


def _unwrap(L, x):
    """Unwrapped positions from LAMMPS's packed image flags."""
    img = np.asarray(L.numpy.extract_atom("image"), dtype=np.int64)
    mask = L.extract_setting("IMGMASK")
    bits = L.extract_setting("IMGBITS")
    bits2 = L.extract_setting("IMG2BITS")
    imax = L.extract_setting("IMGMAX")
    ix = (img & mask) - imax
    iy = ((img >> bits) & mask) - imax
    iz = (img >> bits2) - imax
    lo, hi = L.extract_box()[:2]
    length = np.asarray(hi) - np.asarray(lo)
    return x + np.stack([ix, iy, iz], axis=1) * length


def _state(L):
    """x (unwrapped), v, ids, box of the local atoms, sorted by id."""
    n = L.extract_setting("nlocal")
    ids = np.array(L.numpy.extract_atom("id")[:n], dtype=np.int64)
    x = np.array(L.numpy.extract_atom("x")[:n], dtype=np.float64)
    v = np.array(L.numpy.extract_atom("v")[:n], dtype=np.float64)
    x = _unwrap(L, x)
    order = np.argsort(ids)
    lo, hi = L.extract_box()[:2]
    return {"ids": ids[order], "x": x[order], "v": v[order],
            "box_lo": np.array(lo, dtype=np.float64),
            "box_hi": np.array(hi, dtype=np.float64)}


def lj_initial_state(cells=4, temperature=LJ["temperature"], seed=LJ["seed"]):
    """The LJ melt's state right after ``velocity create``.

    Returns
    -------
    dict
        ``x`` (N, 3) positions [sigma], ``v`` (N, 3) velocities
        [sigma / tau], ``ids`` (N,) LAMMPS atom ids (1..N, rows are in this
        order), ``box_lo``, ``box_hi`` (3,) periodic box bounds [sigma], and
        the constants ``mass``, ``epsilon``, ``sigma``, ``cutoff``, ``dt``.
    """
    L = new_lammps()
    try:
        L.commands_list(lj_commands(cells, "exact", None, temperature, seed))
        out = _state(L)
    finally:
        L.close()
    out.update({k: LJ[k] for k in ("mass", "epsilon", "sigma", "cutoff", "dt")})
    return out


def _energies(L):
    """Total (not per-atom) potential and kinetic energy of the last step;
    the thermo style names both computes, so the pair tallied the energy."""
    return (float(L.extract_compute("pe", 0, 0)), float(L.extract_compute("ke", 0, 0)))


def lj_trajectory(cells=4, steps=50, policy="exact", threads=None, every=None,
                  temperature=LJ["temperature"], seed=LJ["seed"]):
    """LAMMPS's LJ melt state after ``steps`` steps (and every ``every``).

    Returns
    -------
    dict
        ``x0``, ``v0``: initial state as in :func:`lj_initial_state`;
        ``x``, ``v``: (N, 3) after ``steps`` steps, unwrapped, sorted by id;
        ``frames``: list of (step, x, v) every ``every`` steps (empty if
        ``every`` is None); ``box_lo``, ``box_hi``; ``pe`` and ``ke``: the
        total potential and kinetic energy [epsilon] at the start and end.
    """
    if not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an int >= 0, got {steps!r}")
    if every is not None and (not isinstance(every, (int, np.integer)) or every < 1):
        raise ValueError(f"every must be None or an int >= 1, got {every!r}")
    L = new_lammps()
    try:
        L.commands_list(lj_commands(cells, policy, threads, temperature, seed))
        L.commands_list(["compute pe all pe", "compute ke all ke",
                         "thermo_style custom step c_pe c_ke"])
        s0 = _state(L)
        L.command("run 0 post no")
        e0 = _energies(L)
        frames = []
        done = 0
        chunk = every or steps
        while done < steps:
            k = min(chunk, steps - done)
            L.command(f"run {k} pre no post no")
            done += k
            if every is not None:
                s = _state(L)
                frames.append((done, s["x"], s["v"]))
        L.command("run 0 post no")
        e1 = _energies(L)
        s1 = _state(L)
    finally:
        L.close()
    return {"ids": s0["ids"], "x0": s0["x"], "v0": s0["v"], "x": s1["x"],
            "v": s1["v"], "frames": frames, "box_lo": s0["box_lo"],
            "box_hi": s0["box_hi"], "pe": (e0[0], e1[0]), "ke": (e0[1], e1[1]),
            "steps": int(steps), "policy": policy}


# --------------------------------------------------------------------------
# Granular: spheres settling in a box.

#: Contact parameters in the model fastparticles plans, in LAMMPS lj units
#: (d = 1, m = 1).  kn = 2000 and mu = 0.5 follow LAMMPS's granular examples
#: (examples/granular pour); gn = 25 gives a normal restitution of about 0.26.
GRAN = {"d": 1.0, "mass": 1.0, "kn": 2000.0, "gn": 25.0, "gt": 12.5, "mu": 0.5,
        "g": 1.0, "dt": 1e-3, "skin": 0.2, "spacing": 1.0}


def gran_hooke_coeffs(kn, gn, gt, mu, meff):
    """LAMMPS ``gran/hooke`` coefficients for the planned contact model.

    fastparticles' model, for a contact with overlap ``delta``, unit normal
    ``n`` (from j to i), relative velocity ``vr = vi - vj`` with normal part
    ``vn = vr . n`` and tangential part ``vt``::

        F_n = (kn * delta - gn * vn) n
        F_t = -min(mu * |F_n|, gt * |vt|) vt / |vt|

    LAMMPS's ``gran/hooke`` computes ``kn * delta - meff * gamma_n * vn``
    and ``-min(xmu * |F_n|, meff * gamma_t * |vt|)``: its damping
    coefficients are per unit effective mass [1 / time], with ``meff = mi *
    mj / (mi + mj)`` for a pair (m / 2 for equal masses) and ``meff = mi``
    against a ``fix wall/gran`` wall.  So ``gamma_n = gn / meff`` and
    ``gamma_t = gt / meff``; the same gn therefore needs a wall gamma_n half
    the pair's.  ``Kt`` is read but unused by ``gran/hooke`` (no shear
    history); ``dampflag = 1`` keeps the tangential damping (0 zeroes
    gamma_t).  The normal force is not clipped at zero unless
    ``limit_damping`` is given, as in the planned model.

    Parameters
    ----------
    kn : float
        Normal stiffness [force / length].
    gn, gt : float
        Normal and tangential damping [force * time / length = mass / time].
    mu : float
        Coulomb friction coefficient [-].
    meff : float
        Effective mass of the contact [mass].

    Returns
    -------
    tuple
        (Kn, Kt, gamma_n, gamma_t, xmu, dampflag) for ``pair_style
        gran/hooke`` or ``fix wall/gran hooke``.
    """
    for name, val in (("kn", kn), ("gn", gn), ("gt", gt), ("mu", mu)):
        if not np.isfinite(val) or val < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {val!r}")
    if not np.isfinite(meff) or meff <= 0:
        raise ValueError(f"meff must be a finite number > 0, got {meff!r}")
    return (float(kn), 0.0, gn / meff, gt / meff, float(mu), 1)


def _fmt(coeffs):
    return " ".join(repr(float(c)) if not isinstance(c, int) else str(c) for c in coeffs)


def granular_box(n, d=GRAN["d"], spacing=GRAN["spacing"]):
    """Box size and a column of ``n`` spheres on a jittered cubic grid.

    The column is about twice as tall as wide, its first layer at the floor;
    the grid pitch is ``spacing * d``.  With ``spacing`` 1 the spheres touch
    (a dense pile: every step has contacts, the benchmark's case); above 1
    they start apart, jittered by up to ``(spacing - 1) / 5 * d`` per axis,
    and fall freely until they meet.

    Returns
    -------
    width, height : float
        Box [0, width]^2 x [0, height] [length].
    x : (n, 3) ndarray
        Initial positions [length].
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an int >= 1 (number of spheres), got {n!r}")
    if not spacing >= 1.0:
        raise ValueError(f"spacing must be >= 1 (grid pitch in diameters), got {spacing!r}")
    side = max(1, int(np.ceil((n / 2.0) ** (1.0 / 3.0))))
    layers = int(np.ceil(n / side**2))
    pitch = spacing * d
    k = np.arange(n)
    ijk = np.stack([k % side, (k // side) % side, k // side**2], axis=1)
    rng = np.random.default_rng(20250722)
    amp = (spacing - 1.0) / 5.0 * d
    jitter = rng.uniform(-amp, amp, size=(n, 3))
    x = (ijk + 0.5) * pitch + jitter
    # first layer on the floor, none below it: centres at d/2 + 2 amp +- amp
    x[:, 2] += d / 2.0 + 2.0 * amp - 0.5 * pitch
    width = side * pitch
    height = (layers + 2) * pitch
    return width, height, x


def granular_commands(width, height, threads=None, d=GRAN["d"], mass=GRAN["mass"],
                      kn=GRAN["kn"], gn=GRAN["gn"], gt=GRAN["gt"], mu=GRAN["mu"],
                      g=GRAN["g"], dt=GRAN["dt"], skin=GRAN["skin"]):
    """LAMMPS input for a box of spheres, before the atoms are created.

    Equal spheres of diameter ``d`` and mass ``mass``; pair contacts with
    ``gran/hooke`` (meff = mass / 2), walls on all six faces with ``fix
    wall/gran hooke`` (meff = mass); both from the same ``kn, gn, gt, mu``
    through :func:`gran_hooke_coeffs`.  Translational ``fix nve`` only:
    the planned model has no rotation, so omega stays zero and the tangential
    relative velocity is the translational one.
    """
    pair = gran_hooke_coeffs(kn, gn, gt, mu, mass / 2.0)
    wall = gran_hooke_coeffs(kn, gn, gt, mu, mass)
    return _accel(threads) + [
        "units lj",
        "atom_style sphere",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        f"region box block 0 {width!r} 0 {width!r} 0 {height!r}",
        "create_box 1 box",
        f"pair_style gran/hooke {_fmt(pair)}",
        "pair_coeff * *",
        f"neighbor {skin * d!r} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"timestep {dt!r}",
        f"fix grav all gravity {g!r} vector 0 0 -1",
        "fix 1 all nve",
        f"fix wx all wall/gran hooke {_fmt(wall)} xplane 0.0 {width!r}",
        f"fix wy all wall/gran hooke {_fmt(wall)} yplane 0.0 {width!r}",
        f"fix wz all wall/gran hooke {_fmt(wall)} zplane 0.0 {height!r}",
        "thermo 0",
    ], (d, mass)


def create_spheres(L, x, v, d, mass):
    n = len(x)
    L.create_atoms(n, list(range(1, n + 1)), [1] * n,
                   np.ascontiguousarray(x, dtype=np.float64).ravel().tolist(),
                   None if v is None else
                   np.ascontiguousarray(v, dtype=np.float64).ravel().tolist())
    L.commands_list([f"set group all diameter {d!r}", f"set group all mass {mass!r}"])


def granular_lammps(n, threads=None, v0=0.1, **params):
    """A LAMMPS instance holding ``n`` spheres in their box, ready to run.

    ``v0``: amplitude of the uniform random initial velocities [length /
    time]; ``params``: overrides of :data:`GRAN`.  Returns (L, state) where
    state has the initial ``x``, ``v``, ``width``, ``height`` and the
    parameters used.  The caller closes L.
    """
    unknown = set(params) - set(GRAN)
    if unknown:
        raise TypeError(f"unknown granular parameters {sorted(unknown)}; known: {sorted(GRAN)}")
    p = dict(GRAN, **params)
    width, height, x = granular_box(n, p["d"], p["spacing"])
    rng = np.random.default_rng(87287)
    v = rng.uniform(-v0, v0, size=x.shape)
    kw = {k: p[k] for k in ("d", "mass", "kn", "gn", "gt", "mu", "g", "dt", "skin")}
    cmds, (d, mass) = granular_commands(width, height, threads, **kw)
    L = new_lammps()
    try:
        L.commands_list(cmds)
        create_spheres(L, x, v, d, mass)
    except Exception:
        L.close()
        raise
    return L, dict(p, x=x, v=v, width=width, height=height)


def run_granular(n=10_000, threads=None, steps=200, repeats=1, settle=0, **params):
    """Time ``n`` spheres settling in a box (see :func:`granular_lammps`).

    ``settle`` untimed steps run first (contacts established), then
    ``repeats`` timed runs of ``steps`` steps.

    Returns
    -------
    dict
        ``particle_steps_per_s`` (n * steps / wall time of the fastest
        ``run``, setup excluded), ``wall_s``, ``loop_s``, ``fractions``
        (LAMMPS's breakdown), ``neighbor_builds``, ``atoms`` (still in the
        box at the end: none may be lost), ``steps``.
    """
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    if not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ValueError(f"repeats must be an int >= 1, got {repeats!r}")
    if not isinstance(settle, (int, np.integer)) or settle < 0:
        raise ValueError(f"settle must be an int >= 0, got {settle!r}")
    L, _ = granular_lammps(n, threads, **params)
    try:
        if settle:
            L.command(f"run {int(settle)} post no")
        with tempfile.TemporaryDirectory(prefix="fp-lammps-") as d:
            runs = _timed_runs(L, d, steps, repeats)
        natoms = L.get_natoms()
    finally:
        L.close()
    out = _summary(runs, n, steps)
    out["particle_steps_per_s"] = out.pop("atom_steps_per_s")
    out.update(atoms_left=natoms, threads=threads, n=n, settle=int(settle),
               spacing=params.get("spacing", GRAN["spacing"]))
    return out


def _main(argv=None):
    import argparse
    import json
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cells", type=int, default=20)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="none,1,2",
                    help="comma list; 'none' = plain styles")
    ap.add_argument("--policies", default="shipped,exact")
    ap.add_argument("--temperature", type=float, default=LJ["temperature"])
    ap.add_argument("--gran-n", type=int, default=10_000)
    ap.add_argument("--gran-steps", type=int, default=200)
    a = ap.parse_args(argv)
    threads = [None if t == "none" else int(t) for t in a.threads.split(",")]
    print(json.dumps(versions()))
    for pol in a.policies.split(","):
        for t in threads:
            r = run_lj(a.cells, t, pol, a.steps, a.repeats, a.temperature)
            print(json.dumps({"bench": "lj", **r}))
    if a.gran_n > 0:
        for t in threads:
            r = run_granular(a.gran_n, t, a.gran_steps, a.repeats)
            print(json.dumps({"bench": "granular", **r}))


if __name__ == "__main__":
    _main()
