import warnings

import control
import numpy as np
import pytest
from scipy import signal, special

from maryland_mj.controllers import FOPID, PID, Observation
from maryland_mj.controllers.fractional import (
    GrunwaldLetnikov,
    discretize,
    gamma_weights,
    grunwald_letnikov_weights,
    oustaloup,
    refined_oustaloup,
)

WB, WH = 1e-2, 1e3


def exact(w, alpha):
    return (1j * w) ** alpha


def db(x):
    return 20 * np.log10(np.abs(x))


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8, -0.5])
def test_oustaloup_matches_exact_response_in_band(alpha):
    zpk = oustaloup(alpha, WB, WH, 11)
    w = np.logspace(0, 1, 21)  # two decades inside each band edge
    _, h = signal.freqresp(zpk, w)
    assert np.abs(db(h) - db(exact(w, alpha))).max() < 0.02
    assert np.abs(np.rad2deg(np.angle(h) - np.angle(exact(w, alpha)))).max() < 0.6
    # One decade inside the edges the phase droops: measured 1.6°, 2.8°, 4.5° at α = 0.3,
    # 0.5, 0.8 (the error grows with |α|); the gain is still within 0.04 dB.
    w = np.logspace(-1, 2, 31)
    _, h = signal.freqresp(zpk, w)
    assert np.abs(db(h) - db(exact(w, alpha))).max() < 0.04
    assert np.abs(np.rad2deg(np.angle(h) - np.angle(exact(w, alpha)))).max() < 6.0 * abs(alpha)


def test_oustaloup_symmetry_properties():
    alpha, n = 0.5, 9
    zpk = oustaloup(alpha, WB, WH, n)
    zeros, poles = -zpk.zeros, -zpk.poles
    # Zeros and poles interlace geometrically and mirror about the band's centre.
    np.testing.assert_allclose(zeros * poles[::-1], WB * WH, rtol=1e-12)
    assert np.all(zeros < poles) and np.all(poles[:-1] < zeros[1:])
    # Mirror symmetry about the centre ω_c = √(ωb ωh) in log frequency: the phase is
    # even, φ(ω) = φ(ω_c²/ω), and the gain satisfies |H(ω)| |H(ω_c²/ω)| = ω_c^2α, so
    # |H(ω_c)| = ω_c^α exactly; the phase there is α·90° up to the ripple.
    wc = np.sqrt(WB * WH)
    w = np.logspace(-3, 4, 29)
    _, h = signal.freqresp(zpk, w)
    _, hm = signal.freqresp(zpk, wc**2 / w)
    np.testing.assert_allclose(np.angle(h), np.angle(hm), atol=1e-12)
    np.testing.assert_allclose(np.abs(h) * np.abs(hm), wc ** (2 * alpha), rtol=1e-12)
    _, h = signal.freqresp(zpk, [wc])
    assert np.abs(h[0]) == pytest.approx(wc**alpha, rel=1e-12)
    assert np.angle(h[0], deg=True) == pytest.approx(alpha * 90, abs=0.2)
    # s^α · s^−α = 1 exactly.
    w = np.logspace(-4, 5, 50)
    _, hp = signal.freqresp(oustaloup(alpha, WB, WH, n), w)
    _, hm = signal.freqresp(oustaloup(-alpha, WB, WH, n), w)
    np.testing.assert_allclose(hp * hm, 1.0, rtol=1e-10)
    # Gains at the extremes: ωb^α at DC, ωh^α at high frequency.
    _, edge = signal.freqresp(zpk, [1e-9, 1e12])
    np.testing.assert_allclose(np.abs(edge), [WB**alpha, WH**alpha], rtol=1e-6)


def test_refined_oustaloup_matches_up_to_published_gain_factor():
    alpha = 0.5
    zpk = refined_oustaloup(alpha, WB, WH, 11)
    w = np.logspace(-1, 2, 31)
    _, h = signal.freqresp(zpk, w)
    offset = 20 * alpha * np.log10(9 / 10)  # the formula's constant (d/b)^α: -0.458 dB
    assert np.abs(db(h) - db(exact(w, alpha)) - offset).max() < 0.02
    # Its point: better phase near the top of the band than plain Oustaloup.
    err_ref = np.abs(np.angle(h, deg=True) - alpha * 90)
    _, ho = signal.freqresp(oustaloup(alpha, WB, WH, 11), w)
    err_oust = np.abs(np.angle(ho, deg=True) - alpha * 90)
    assert err_ref[-1] < 0.3 < err_oust[-1]
    assert 0.0 in zpk.zeros  # zero DC gain


def test_gl_weights_equal_gamma_formula():
    for alpha in (0.5, 0.3, -0.5, 1.7):
        np.testing.assert_allclose(
            grunwald_letnikov_weights(alpha, 200), gamma_weights(alpha, 200), rtol=1e-10, atol=1e-15
        )
    np.testing.assert_allclose(grunwald_letnikov_weights(1.0, 4), [1, -1, 0, 0])


@pytest.mark.parametrize(
    ("alpha", "p"), [(0.5, 1.0), (0.5, 2.0), (0.3, 1.5), (1.5, 2.0), (1.3, 2.5)]
)
def test_gl_derivative_of_power(alpha, p):
    """D^α t^p = Γ(p+1)/Γ(p+1−α) t^(p−α) (Riemann–Liouville from t = 0)."""
    dt, n = 1e-3, 2001
    t = np.arange(n) * dt
    op = GrunwaldLetnikov(alpha, dt, memory=n)  # full memory
    y = np.array([op.step(np.full(3, tt**p))[0] for tt in t])
    closed = special.gamma(p + 1) / special.gamma(p + 1 - alpha) * t ** (p - alpha)
    late = t > 0.5
    assert np.abs(y[late] / closed[late] - 1).max() < 2e-3


def test_gl_integral_of_step_is_first_order_accurate():
    """D^−1.5 of a unit step is t^1.5/Γ(2.5); GL's error is first order, ∝ Ts/t."""
    dt, n, alpha = 1e-3, 2001, -1.5
    t = np.arange(n) * dt
    op = GrunwaldLetnikov(alpha, dt, memory=n)
    y = np.array([op.step(np.ones(3))[0] for _ in t])
    closed = t ** (-alpha) / special.gamma(1 - alpha)
    late = t > 0.5
    err = np.abs(y[late] / closed[late] - 1)
    # Measured: 3.7e-3 at t = 0.5 s, 0.94e-3 at 2 s: err·t ≈ 1.9e-3 s ≈ 1.25·|α|·Ts.
    assert (err * t[late]).max() < 2e-3 and err[-1] < 1e-3


def test_gl_short_memory_error_is_bounded():
    dt, n = 1e-3, 3001
    t = np.arange(n) * dt
    errors = []
    full = GrunwaldLetnikov(0.5, dt, memory=n)
    yf = np.array([full.step(np.full(3, tt))[0] for tt in t])
    for memory in (500, 1500, 2500):
        short = GrunwaldLetnikov(0.5, dt, memory=memory)
        ys = np.array([short.step(np.full(3, tt))[0] for tt in t])
        errors.append(abs(ys[-1] - yf[-1]) / yf[-1])
        # Within its memory the short operator is exact.
        np.testing.assert_allclose(ys[:memory], yf[:memory], rtol=1e-12)
    # Truncating a ramp's history: 43 % at L = 0.5 s (t = 3 s), shrinking with L.
    assert 0.3 < errors[0] < 0.5 and errors[0] > errors[1] > errors[2] > 0


def test_oustaloup_derivative_of_power():
    alpha, p, dt = 0.5, 1.0, 1e-3
    t = np.arange(int(6 / dt) + 1) * dt
    filt = discretize(oustaloup(alpha, 1e-3, 1e3, 15), dt)
    y = np.array([filt.step(np.full(3, tt**p))[0] for tt in t])
    closed = special.gamma(p + 1) / special.gamma(p + 1 - alpha) * t ** (p - alpha)
    window = (t > 1) & (t < 6)
    assert np.abs(y[window] / closed[window] - 1).max() < 0.02


@pytest.mark.parametrize("alpha", [0.5, -0.4])
def test_discrete_realisation_matches_continuous_below_nyquist(alpha):
    ts = 1e-3
    zpk = oustaloup(alpha, WB, 2 / ts, 11)
    filt = discretize(zpk, ts)
    w = np.logspace(-2, np.log10(0.1 * np.pi / ts), 40)  # up to a tenth of Nyquist
    _, h = signal.freqresp(zpk, w)
    assert np.abs(filt.frequency_response(w) / h - 1).max() < 1e-2
    w = w[w < 0.01 * np.pi / ts]
    _, h = signal.freqresp(zpk, w)
    assert np.abs(filt.frequency_response(w) / h - 1).max() < 1e-3


def test_discrete_realisation_is_stable_for_any_period():
    for ts in (1e-5, 1e-3, 0.1, 10.0):
        filt = discretize(oustaloup(0.5, WB, WH, 11), ts)
        assert np.abs(np.linalg.eigvals(filt.a)).max() < 1.0
        assert filt.order >= 11


def test_fopid_caps_band_at_two_over_ts():
    ctrl = FOPID(kp=1, ki=1, kd=1, lam=0.5, mu=0.5, wh=1e5)
    with pytest.warns(UserWarning, match=r"exceeds 2/Ts=2000"):
        ctrl.reset(1e-3, 36.0)


def _drive(ctrl, errors, ts=1e-3, vmax=1e9):
    ctrl.reset(ts, vmax)
    obs = Observation()
    out = []
    for e in errors:
        obs.omega_des = e
        out.append(ctrl.update(obs).copy())
    return np.array(out)


def test_fopid_with_integer_orders_is_the_pid():
    rng = np.random.default_rng(1)
    errors = rng.normal(size=(300, 3))
    pid = _drive(PID(kp=0.3, ki=2.0, kd=0.05), errors)
    fopid = _drive(FOPID(kp=0.3, ki=2.0, kd=0.05, lam=1.0, mu=1.0), errors)
    np.testing.assert_allclose(fopid, pid, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", ["oustaloup", "refined", "gl"])
def test_fopid_keeps_integral_action(method):
    ctrl = FOPID(ki=1.0, lam=0.5, mu=0.5, method=method, memory=200, wh=100.0)
    out = _drive(ctrl, np.ones((20000, 3)), ts=1e-2)
    # 200 s of constant error: the integral keeps growing (a truncated s^-λ would not).
    assert out[-1, 0] > out[10000, 0] > out[1000, 0] > 0


@pytest.mark.parametrize("method", ["oustaloup", "refined", "gl"])
def test_fopid_derivative_term_matches_fractional_derivative(method):
    """KD D^μ of a ramp e = t is KD t^(1−μ)/Γ(2−μ)."""
    ts, mu = 1e-3, 0.5
    t = np.arange(3001) * ts
    ctrl = FOPID(kd=1.0, mu=mu, lam=1.0, method=method, wb=1e-3, n=15, memory=4000)
    out = _drive(ctrl, np.repeat(t[:, None], 3, axis=1), ts=ts)[:, 0]
    closed = t ** (1 - mu) / special.gamma(2 - mu)
    window = t > 1.0
    assert np.abs(out[window] / closed[window] - 1).max() < 0.02


def test_bad_fractional_arguments():
    with pytest.raises(ValueError, match="alpha"):
        oustaloup(1.5, WB, WH, 5)
    with pytest.raises(ValueError, match="band"):
        oustaloup(0.5, 10.0, 1.0, 5)
    with pytest.raises(ValueError, match="positive integer"):
        oustaloup(0.5, WB, WH, 0)
    with pytest.raises(ValueError, match=r"lam must lie in \[0, 2\)"):
        FOPID(lam=2.0)
    with pytest.raises(ValueError, match="mu"):
        FOPID(mu=-0.1)
    with pytest.raises(ValueError, match="method"):
        FOPID(method="crone")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        discretize(oustaloup(0.5, WB, WH, 5), 1e-3)


@pytest.mark.parametrize("method", ["oustaloup", "refined"])
@pytest.mark.parametrize("alpha", [1.3, 1.5, 1.8])
def test_fopid_derivative_above_one_matches_exact_response(method, alpha):
    """s^α for 1 < α < 2 (a backward difference times s^(α−1)) against (jω)^α in band."""
    ts = 1e-3
    op = FOPID(method=method).operator(alpha, ts, refined=method == "refined")
    w = np.logspace(0, 1, 21)  # two decades inside the band [1e-2, 1e3] rad/s
    h = op.frequency_response(w)
    assert np.abs(db(h) - db(exact(w, alpha))).max() < 0.2
    assert np.abs(np.angle(h / exact(w, alpha), deg=True)).max() < 2.0


def _controller_response(ctrl, w, ts=1e-3):
    """C(e^{jωTs}) of a linear controller's realisation (one joint)."""
    a, b, c, d, _ = ctrl.realisation(ts)
    sys = control.ss(a, np.reshape(b, (-1, 1)), np.reshape(c, (1, -1)), d, dt=ts)
    return control.frequency_response(sys, w).complex.reshape(-1)


@pytest.mark.parametrize("method", ["oustaloup", "refined"])
@pytest.mark.parametrize("lam", [0.5, 1.3, 1.7])
def test_fopid_integral_of_any_order_matches_exact_response(method, lam):
    """KI s^−λ realised as s^(1−λ)/s, 0 < λ < 2: the whole controller against (jω)^−λ."""
    w = np.logspace(0, 1, 21)
    h = _controller_response(FOPID(ki=1.0, lam=lam, method=method), w)
    assert np.abs(db(h) - db(exact(w, -lam))).max() < 0.2
    assert np.abs(np.angle(h / exact(w, -lam), deg=True)).max() < 2.0


@pytest.mark.parametrize("method", ["oustaloup", "refined", "gl"])
@pytest.mark.parametrize("mu", [0.5, 1.5])
def test_fopid_derivative_of_parabola_matches_closed_form(method, mu):
    """KD D^μ of e = t² is 2 t^(2−μ)/Γ(3−μ), for orders below and above one."""
    ts = 1e-3
    t = np.arange(3001) * ts
    ctrl = FOPID(kd=1.0, mu=mu, lam=1.0, method=method, wb=1e-3, n=15, memory=4000)
    out = _drive(ctrl, np.repeat((t**2)[:, None], 3, axis=1), ts=ts)[:, 0]
    closed = 2 * t ** (2 - mu) / special.gamma(3 - mu)
    window = t > 1.0
    assert np.abs(out[window] / closed[window] - 1).max() < 0.02


@pytest.mark.parametrize("method", ["oustaloup", "refined", "gl"])
def test_fopid_integral_above_one_matches_closed_form(method):
    """KI D^−λ of a unit step is t^λ/Γ(1+λ) (λ = 1.5: a fractional double integral)."""
    ts, lam = 1e-3, 1.5
    t = np.arange(3001) * ts
    ctrl = FOPID(ki=1.0, lam=lam, mu=1.0, method=method, wb=1e-3, n=15, memory=4000)
    out = _drive(ctrl, np.ones((t.size, 3)), ts=ts)[:, 0]
    closed = t**lam / special.gamma(1 + lam)
    window = t > 1.0
    assert np.abs(out[window] / closed[window] - 1).max() < 0.02


# ------------------------------------------------------- an order that gives no filter


def test_an_oustaloup_order_without_a_finite_filter_is_refused(tmp_path, capsys, monkeypatch):
    from maryland_mj import cli
    from maryland_mj.controllers import fopid

    out = tmp_path / "out"
    argv = ["compare", "--controllers", "pid,fopid(n=64, method=refined)", "--out", str(out)]
    assert cli.main([*argv, "--duration", "0.2", "--quiet", "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "maryland-bench: error: FOPID n=64 exceeds the limit of 63 "
        "(controllers.fopid.MAX_FILTER_ORDER; a higher order gives no finite filter)"
    ]
    assert not out.exists()
    # At the limit the filter is finite at the finest period and a wide band ...
    wide = FOPID(kp=1, ki=1, kd=1, lam=0.3, mu=0.7, n=63, wb=1e-5, wh=1e6, method="refined")
    a, b, c, d, _ = wide.realisation(1e-4)
    assert all(np.isfinite(x).all() for x in (a, b, c, d))
    # ... and one past what the limit foresaw is refused by the realisation, not run as NaN.
    monkeypatch.setattr(fopid, "MAX_FILTER_ORDER", 10_000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(ValueError, match=r"FOPID n=150: its oustaloup filter is not finite"):
            FOPID(kp=1, ki=1, kd=1, lam=0.5, mu=0.5, n=150).realisation(1e-3)


# ------------------------------------------------- bad FOPID settings found before the work


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("FOPID(n=0)", "FOPID n must be an integer >= 1, got 0"),
        ("FOPID(wb=10.0, wh=1.0)", "FOPID band must satisfy 0 < wb < wh"),
        ("FOPID(memory=100000000, method=gl)", "exceeds the limit of 1000000"),
        ("FOPID(lam=2.5)", "FOPID lam must lie in [0, 2)"),
    ],
)
def test_bad_fopid_settings_fail_before_simulating(
    tmp_path, capsys, spec, message, bad_input, short_options
):
    out = tmp_path / "out"
    bad_input(
        capsys, ["compare", "--controllers", spec, "--out", str(out), *short_options], message, out
    )
