import numpy as np
from scipy.signal import savgol_filter

from roundabout_env.kinematics import DT, kinematics, savgol_operators, smooth


def test_operators_equal_scipy_interp_mode():
    rng = np.random.default_rng(0)
    for n in (11, 12, 40, 230):
        xy = rng.normal(size=(n, 2)).cumsum(0)
        for d, s in enumerate(savgol_operators(n)):
            ref = savgol_filter(xy, 11, 3, deriv=d, delta=DT, axis=0, mode="interp")
            assert np.allclose(s @ xy, ref, atol=1e-9)
            assert np.allclose(smooth(xy)[d], ref, atol=1e-9)


def test_cubic_motion_is_exact():
    t = np.arange(60) * DT
    xy = np.c_[2 * t + 0.5 * t ** 2 + 0.1 * t ** 3, np.zeros_like(t)]
    k = kinematics(xy)
    assert np.allclose(k.speed, 2 + t + 0.3 * t ** 2, atol=1e-9)
    assert np.allclose(k.a_lon, 1 + 0.6 * t, atol=1e-9)
    assert np.allclose(k.j_lon, 0.6, atol=1e-9)
    assert np.allclose(k.a_lat, 0, atol=1e-12)


def test_smoothing_removes_rounding_noise_in_jerk():
    # 1 mm rounding: raw triple differences give a large jerk, the fit a small one
    t = np.arange(200) * DT
    xy = np.round(np.c_[8.1234567 * t + 0.00037, 0.2 * np.sin(t)], 3)
    raw_jerk = np.diff(xy[:, 0], 3) / DT ** 3
    assert np.sqrt((raw_jerk ** 2).mean()) > 1.0
    assert np.sqrt((kinematics(xy).j_lon[10:-10] ** 2).mean()) < 0.3 * np.sqrt((raw_jerk ** 2).mean())


def test_heading_held_at_standstill():
    # brake at 2 m/s^2 from 5 m/s along the diagonal, then stand for 3 s
    t = np.arange(26) * 0.1
    s = 5 * t - t ** 2
    s = np.r_[s, np.full(30, s[-1])]
    xy = np.c_[s, s] / np.sqrt(2)
    k = kinematics(xy)
    assert np.allclose(k.heading[-5:], np.pi / 4, atol=0.05)
