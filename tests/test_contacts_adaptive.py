"""rk45 with collision planes: contacts are part of the error control.

Against closed forms computed here: a ball dropped from height H with
restitution e (impact speed v0 = sqrt(2 g H), bounce k at
t_k = t_1 + sum_{j<k} 2 e^j v0 / g, apex e^(2k) H), and a block sliding
with Coulomb friction mu from speed u0 (stops after u0^2 / (2 mu g) at
t = u0 / (mu g)).  Frames every 0.6 s, much longer than a bounce, as in the
report: the adaptive step must not grow past the contacts.
"""

import numpy as np
import pytest

import fastparticles as fp

G = 9.81


def bounce_closed_form(t, H, e):
    """(z, vz, bounces so far) of the dropped ball at time t (before the
    bounces accumulate at t_inf)."""
    v0 = np.sqrt(2 * G * H)
    tk = np.sqrt(2 * H / G)
    if t < tk:
        return H - G * t * t / 2, -G * t, 0
    k, u = 1, e * v0
    while True:
        flight = 2 * u / G
        if t < tk + flight:
            s = t - tk
            return u * s - G * s * s / 2, u - G * s, k
        tk, u, k = tk + flight, u * e, k + 1
        assert k < 200, "past the accumulation time of the bounces"


def bounce_times(H, e, count):
    v0 = np.sqrt(2 * G * H)
    t = [np.sqrt(2 * H / G)]
    for j in range(1, count):
        t.append(t[-1] + 2 * e ** j * v0 / G)
    return np.array(t)


def _ball(H, e, x0=(0.2, -0.1)):
    s = fp.Scene()
    s.add_particles([[x0[0], x0[1], H]], v=[[0.0, 0.0, 0.0]], mass=0.3)
    s.add(fp.Gravity((0.0, 0.0, -G)))
    s.add(fp.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), restitution=e, friction=0.0))
    return s


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_bouncing_ball_matches_closed_form(rtol):
    H, e, atol = 1.3, 0.8, 1e-10
    s = _ball(H, e)
    tr = s.run(4.2, dt=0.6, method="rk45", record_every=1, record_v=True, rtol=rtol, atol=atol)
    v0 = np.sqrt(2 * G * H)
    tb = bounce_times(H, e, 40)
    seen = set()
    for t, x, v in zip(tr.t, tr.x[:, 0], tr.v[:, 0]):
        z, vz, k = bounce_closed_form(t, H, e)
        # errors grow with the bounces (each located within the tolerance)
        assert abs(x[2] - z) <= 200 * rtol * H, (t, x[2], z)
        assert abs(v[2] - vz) <= 20 * rtol * v0 * (k + 1), (t, v[2], vz)
        np.testing.assert_array_equal(x[:2], [0.2, -0.1])  # no friction: x, y untouched
        if k:
            # the apex of the current flight, from energy, and the time of
            # the last bounce, from the speed at the ground
            apex = x[2] + v[2] ** 2 / (2 * G)
            assert abs(apex - e ** (2 * k) * H) <= 200 * rtol * H, (t, apex, k)
            t_bounce = t - (np.sqrt(v[2] ** 2 + 2 * G * x[2]) - v[2]) / G
            assert abs(t_bounce - tb[k - 1]) <= 100 * rtol * (k + 1), (t, t_bounce, tb[k - 1])
            seen.add(k)
    assert len(seen) >= 5  # frames in the flights after several bounces


def test_bouncing_ball_comes_to_rest_after_the_bounces_accumulate():
    H, e = 1.3, 0.8
    t_inf = np.sqrt(2 * H / G) + 2 * e * np.sqrt(2 * G * H) / (G * (1 - e))
    s = _ball(H, e)
    tr = s.run(t_inf + 1.2, dt=0.6, method="rk45", record_every=1, record_v=True,
               rtol=1e-7, atol=1e-10)
    assert tr.t[-1] > t_inf
    assert abs(s.x[0, 2]) <= 1e-8 and abs(s.v[0, 2]) <= 1e-6
    s.run(s.t + 3.0, dt=0.6, method="rk45", rtol=1e-7, atol=1e-10)  # rests, no buzz
    assert abs(s.x[0, 2]) <= 1e-8 and s.v[0, 2] == 0.0


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_friction_stopping_distance_matches_closed_form(rtol):
    mu, u0 = 0.35, np.array([2.4, -1.1, 0.0])
    speed = np.linalg.norm(u0)
    d_stop = speed ** 2 / (2 * mu * G)
    t_stop = speed / (mu * G)
    s = fp.Scene()
    x0 = np.array([0.5, 0.25, 0.0])
    s.add_particles([x0], v=[u0], mass=2.0)
    s.add(fp.Gravity((0.0, 0.0, -G)))
    s.add(fp.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), restitution=0.3, friction=mu))
    tr = s.run(2.4, dt=0.6, method="rk45", record_every=1, record_v=True, rtol=rtol,
               atol=1e-10)
    unit = u0 / speed
    for t, x, v in zip(tr.t, tr.x[:, 0], tr.v[:, 0]):
        tt = min(t, t_stop)
        dist = speed * tt - mu * G * tt * tt / 2
        np.testing.assert_allclose(x, x0 + dist * unit, rtol=0, atol=50 * rtol * d_stop)
        np.testing.assert_allclose(v, (speed - mu * G * tt) * unit, rtol=0,
                                   atol=50 * rtol * speed)
    travelled = np.linalg.norm(s.x[0] - x0)
    assert abs(travelled - d_stop) <= 50 * rtol * d_stop
    assert tr.t[-1] > t_stop and np.all(s.v[0] == 0.0)


def test_thrown_ball_bounces_along_with_friction_on_a_tilted_plane():
    # A plane through the origin with a tilted normal: the ball must stay on
    # its side and land at the closed-form time of the first impact.
    n = np.array([0.3, 0.0, 1.0])
    n /= np.linalg.norm(n)
    s = fp.Scene()
    x0 = np.array([0.0, 0.0, 2.0])
    v0 = np.array([1.5, 0.4, 0.0])
    s.add_particles([x0], v=[v0])
    s.add(fp.Gravity((0.0, 0.0, -G)))
    s.add(fp.Plane((0.0, 0.0, 0.0), tuple(n), restitution=0.6, friction=0.2))
    # first impact: n.(x0 + v0 t - g t^2 / 2 z) = 0
    a, b, c = -G * n[2] / 2, n @ v0, n @ x0
    t1 = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    tr = s.run(t1 - 1e-3, dt=0.6, method="rk45", record_every=1, record_v=True, rtol=1e-8,
               atol=1e-10)
    np.testing.assert_allclose(s.x[0], x0 + v0 * s.t - [0, 0, G * s.t ** 2 / 2], atol=1e-7)
    s.run(t1 + 1e-3, dt=0.6, method="rk45", rtol=1e-8, atol=1e-10)
    assert n @ s.v[0] > 0  # bounced off
    assert n @ s.x[0] >= -1e-9
