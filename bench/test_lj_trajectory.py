"""fastparticles follows LAMMPS's own LJ melt trajectory (issue 11).

Starts from the state LAMMPS creates (``bench.lammps_ref.lj_initial_state``:
its fcc lattice and its ``velocity create`` stream) and steps the Scene API
with velocity Verlet next to LAMMPS with the exact neighbour policy.  The
two codes sum the same pairs in different orders, so they agree to round-off
grown by the melt's chaos over the steps compared.  Skipped without
``lammps`` (the bench extra).  No timing.
"""

import numpy as np
import pytest

pytest.importorskip("lammps")

from . import lammps_ref as ref  # noqa: E402
from .lj_melt import melt_scene  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _image(d, box):
    return d - box * np.rint(d / box)


@pytest.mark.parametrize("threads", [1, 2])
def test_follows_lammps_trajectory(threads):
    import fastparticles as fp
    cells, steps, every = 4, 60, 10
    t = ref.lj_trajectory(cells, steps, policy="exact", every=every)
    box = t["box_hi"] - t["box_lo"]
    old = fp.get_threads()
    fp.set_threads(threads)
    try:
        s = melt_scene(x=t["x0"], v=t["v0"], side=(t["box_lo"], t["box_hi"]))
        e0 = s.energy()
        assert e0.potential == pytest.approx(t["pe"][0], rel=1e-13)
        assert e0.kinetic == pytest.approx(t["ke"][0], rel=1e-13)
        done = 0
        for step, x, v in t["frames"]:
            s.step(ref.LJ["dt"], step - done, method="verlet")
            done = step
            # positions wrapped here, unwrapped there: compare minimum images
            dx = np.max(np.abs(_image(s.x - x, box)))
            dv = np.max(np.abs(s.v - v))
            assert dx < 1e-12 and dv < 1e-11, (step, dx, dv)  # 1e-14, 1e-13 seen
        e1 = s.energy()
    finally:
        fp.set_threads(old)
    assert e1.potential == pytest.approx(t["pe"][1], rel=1e-12)
    assert e1.kinetic == pytest.approx(t["ke"][1], rel=1e-12)
    # the atoms moved: a trajectory was compared, not a lattice
    assert np.max(np.abs(_image(t["x"] - t["x0"], box))) > 0.3
