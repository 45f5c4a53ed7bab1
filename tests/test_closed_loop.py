"""Closed-loop flutter of the LQG loop: the scan convention on analytic families, synthetic plant
checks, then karpel1981 for every flap."""
import control
import numpy as np
import pytest

from flutter_sim import flaps, structure
from flutter_sim.flutter import find_flutter
from flutter_controller import closed_loop, designs, lqg
from test_plant import QuasiSteadyModel


def spectral_abscissa(matrix):
    return np.max(np.linalg.eigvals(matrix).real)


def window_matrix(v, window=(0.5, 0.8)):
    """2x2 oscillator with growth rate -(v - lo)(v - hi): unstable exactly for lo < v < hi."""
    lo, hi = window
    sigma = -(v - lo) * (v - hi)
    return np.array([[sigma, 1.0], [-1.0, sigma]])


class WindowLoop:
    """A 'model' and a 'design' whose fixed closed-loop matrix is `window_matrix`."""

    n_states = 2
    outputs = ("plunge",)

    def __init__(self, window):
        self.window = window

    def state_matrices(self, v):
        return window_matrix(v, self.window), np.zeros(2)

    def measurement_matrix(self, outputs):
        return np.zeros((1, 2))

    def closed_loop_matrix(self, A, B, C):
        return A


def test_scan_finds_the_first_crossing_from_the_bottom_in_either_direction():
    upward = closed_loop.stability_limit(window_matrix, 0.2, 2.0, 2)
    assert upward.speed == pytest.approx(0.5, rel=2e-6) and not upward.unstable_at_start
    assert upward.eigenvalue.real == pytest.approx(0.0, abs=1e-5) and upward.mode == "plunge"
    downward = closed_loop.stability_limit(window_matrix, 1.2, 0.2, 2)
    assert downward.speed == pytest.approx(0.8, rel=2e-6)
    assert closed_loop.stability_limit(window_matrix, 1.2, 2.0, 2).speed is None


def test_a_loop_unstable_at_the_bottom_is_reported_there():
    limit = closed_loop.stability_limit(lambda v: window_matrix(v, (0.1, 0.3)), 0.2, 2.0, 2)
    assert limit.unstable_at_start and limit.speed == 0.2
    assert limit.eigenvalue.real == pytest.approx(0.01) and limit.mode == "plunge"


@pytest.mark.parametrize("window, v_design, at_design, interval", [
    ((0.5, 0.8), 1.2, True, (0.8, None)),     # loses stability below v*_d: interval from 0.8 up
    ((0.5, 0.8), 0.65, False, None),          # unstable at its design speed
    ((1.5, 3.0), 1.2, True, (0.2, 1.5)),      # stable from the bottom up to 1.5
])
def test_fixed_design_stability_interval(window, v_design, at_design, interval):
    loop = WindowLoop(window)
    result = closed_loop.fixed_design_stability(loop, loop, v_design, 0.2, 2.0)
    assert result.flutter.speed == pytest.approx(window[0], rel=2e-6)
    assert result.stable_at_design is at_design
    if interval is None:
        assert result.stable_interval is None and not result.stable_from_bottom
    else:
        assert result.stable_interval.lower == pytest.approx(interval[0], rel=2e-6)
        assert (result.stable_interval.upper is None if interval[1] is None
                else result.stable_interval.upper == pytest.approx(interval[1], rel=2e-6))
        assert result.stable_from_bottom is (interval[0] == 0.2)


# The quasi-steady model's fixed LQG holds from the scan bottom only with a slow filter (sensor
# noise 1e-2 rad; with 1e-3 it destabilises the wing at 0.2 v*_f, measured).
SYNTHETIC_OPTIONS = {"noise": {"load_intensity": 1e-6, "sensor_std": 1e-2}}


@pytest.fixture(scope="module")
def synthetic():
    model = QuasiSteadyModel()
    open_loop = find_flutter(lambda v: model.state_matrices(v)[0], 0.05, 2.0, mu=model.params.mu)
    return model, open_loop, closed_loop.closed_loop_flutter(model, open_loop, options=SYNTHETIC_OPTIONS)


def test_stability_limit_of_the_open_loop_is_find_flutter(synthetic):
    model, open_loop, _ = synthetic
    limit = closed_loop.stability_limit(lambda v: model.state_matrices(v)[0], 0.05, 2.0, model.n_states)
    assert limit.speed == pytest.approx(open_loop.flutter_speed, rel=1e-5)
    assert limit.mode == open_loop.unstable_mode
    assert abs(limit.eigenvalue.imag) == pytest.approx(open_loop.frequency_ratio, rel=1e-4)


def loop_matrix_by_hand(model, compensator, v):
    """Plant at v with the compensator x_hat' = (A_d - B_d K - L C_d) x_hat + L y, u = -K x_hat."""
    design = compensator.detail
    A, B = model.state_matrices(v)
    B = B.reshape(-1, 1)
    C = model.measurement_matrix()
    K, L = design.lqr_gain, design.kalman_gain
    A_c = design.A - design.B @ K - L @ design.C
    return np.block([[A, -B @ K], [L @ C, A_c]])


def check_limit(model, result, options=None):
    """Fixed design: stable on a grid from the scan bottom to just below its limit (eigenvalues
    of a hand-assembled loop, not the search), unstable just above; scheduled at least as high."""
    design = result.fixed_design.design
    v_f, v_fc, v_d = result.open_loop.flutter_speed, result.fixed.speed, result.design_speed
    assert v_d == pytest.approx(lqg.DEFAULT_DESIGN_SPEED_RATIO * v_f)
    assert result.fixed.scan_start == pytest.approx(closed_loop.SPEED_RANGE_RATIOS[0] * v_f)
    assert v_fc > v_f
    grid = np.linspace(result.fixed.scan_start, 0.999 * v_fc, 120)
    assert max(spectral_abscissa(loop_matrix_by_hand(model, design, v)) for v in grid) < 0
    assert spectral_abscissa(loop_matrix_by_hand(model, design, v_d)) < 0
    assert spectral_abscissa(loop_matrix_by_hand(model, design, 1.001 * v_fc)) > 0
    assert result.fixed_design.stable_at_design and result.fixed_design.stable_from_bottom
    assert result.increase_percent_fixed == pytest.approx(100 * (v_fc / v_f - 1))
    # Scheduled: stable at every scanned speed (separation), hence at least as high as fixed.
    if result.scheduled.speed is None:
        for v in np.linspace(result.scheduled.scan_start, result.scheduled.scan_end, 5):
            assert spectral_abscissa(closed_loop.scheduled_closed_loop_matrix(model, v, options=options)) < 0
        assert result.scheduled.scan_end >= v_fc
    else:
        assert result.scheduled.speed >= v_fc


def test_synthetic_closed_loop_flutter(synthetic):
    model, _, result = synthetic
    check_limit(model, result, SYNTHETIC_OPTIONS)


def test_scheduled_loop_has_the_regulator_and_filter_poles(synthetic):
    model, open_loop, _ = synthetic
    v = 1.3 * open_loop.flutter_speed
    design = lqg.design_for_model(model, v, designs.default_dt(model))
    A, B = model.state_matrices(v)
    expected = np.concatenate([np.linalg.eigvals(A - B.reshape(-1, 1) @ design.lqr_gain),
                               np.linalg.eigvals(A - design.kalman_gain @ model.measurement_matrix())])
    poles = np.linalg.eigvals(closed_loop.scheduled_closed_loop_matrix(model, v))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(expected), atol=1e-7)


@pytest.fixture(scope="module", params=flaps.FLAP_KINDS)
def karpel(request):
    from flutter_sim.aeroelastic import build_model
    model = build_model(structure.preset("karpel1981"), request.param, 0.0)
    open_loop = find_flutter(lambda v: model.state_matrices(v)[0], 0.05, 2.0, mu=model.params.mu)
    return model, closed_loop.closed_loop_flutter(model, open_loop)


def test_karpel_closed_loop_flutter_exceeds_open_loop_for_every_flap(karpel):
    model, result = karpel
    check_limit(model, result)


def test_auto_design_speed_picks_the_highest_flutter_speed_stable_from_the_bottom(synthetic):
    model, open_loop, _ = synthetic
    choice = closed_loop.choose_design_speed(model, open_loop, options=SYNTHETIC_OPTIONS, ratios=(1.0, 1.1, 1.2),
                                             n_grid=30)
    assert set(choice.candidates) == {1.0, 1.1, 1.2}
    eligible = {r: c for r, c in choice.candidates.items() if c.stable_from_bottom}
    assert eligible and choice.ratio in eligible
    speed = lambda c: np.inf if c.flutter.speed is None else c.flutter.speed
    assert speed(choice.chosen) == max(speed(c) for c in eligible.values())
    result = closed_loop.closed_loop_flutter(model, open_loop, options=SYNTHETIC_OPTIONS, design_speed_ratio="auto",
                                             n_grid=30)
    assert result.fixed_design is result.design_speed_choice.chosen
    assert result.design_speed == pytest.approx(result.design_speed_choice.ratio * open_loop.flutter_speed)
    assert set(result.design_speed_choice.candidates) == set(closed_loop.AUTO_DESIGN_SPEED_RATIOS)


def test_margins_of_a_hand_computed_loop():
    # L(s) = 4 / (s + 1)^3: phase crossover at omega = sqrt(3) where abs(L) = 1/2, so the gain
    # margin is 2 (6.02 dB); gain crossover at omega^2 = 4^(2/3) - 1, phase margin
    # 180 - 3 atan(omega).
    margins = closed_loop.loop_margins(lambda w: 4.0 / (1j * w + 1.0) ** 3)
    assert margins.gain_margin_upper_db == pytest.approx(20 * np.log10(2.0), abs=1e-9)
    assert margins.gain_margin_lower_db is None
    assert margins.phase_crossover == pytest.approx(np.sqrt(3.0), rel=1e-9)
    w_gc = np.sqrt(4.0 ** (2 / 3) - 1.0)
    assert margins.gain_crossover == pytest.approx(w_gc, rel=1e-9)
    assert margins.phase_margin_deg == pytest.approx(180 - 3 * np.degrees(np.arctan(w_gc)), abs=1e-7)


def test_margins_of_the_actuator_loop_are_where_the_closed_loop_loses_stability(synthetic):
    # Break the loop of plant + compensator at the actuator input: scaling the compensator by
    # the gain margin (or rotating it by the phase margin) puts a closed-loop root on the axis.
    model, open_loop, _ = synthetic
    v = 1.05 * open_loop.flutter_speed
    compensator = designs.design("pd", model, v, designs.default_dt(model))
    A, B = model.state_matrices(v)
    C = model.measurement_matrix(compensator.outputs)
    # L = -K G from python-control's own series connection.
    G = control.ss(A, B.reshape(-1, 1), C, 0)
    loop = -1 * (compensator.state_space() * G)
    ours = closed_loop.actuator_loop(model, compensator, v)
    for w in (0.1, 0.7, 3.0):
        assert ours(w) == pytest.approx(complex(loop(1j * w)), rel=1e-9)
    margins = closed_loop.stability_margins(model, compensator, v)
    for db in (margins.gain_margin_upper_db, margins.gain_margin_lower_db):
        if db is None:
            continue
        A_c, B_c, C_c, D_c = compensator.continuous
        factor = 10 ** (db / 20)
        scaled = np.block([[A + factor * B.reshape(-1, 1) @ D_c @ C, factor * B.reshape(-1, 1) @ C_c], [B_c @ C, A_c]])
        assert abs(spectral_abscissa(scaled)) < 1e-6
    assert margins.phase_margin_deg is None or 0 < margins.phase_margin_deg <= 180


def test_frequency_scaled_model_scales_the_in_vacuo_frequencies(synthetic):
    model, _, _ = synthetic
    from flutter_sim import structure as st
    nominal = np.sort(np.abs(np.linalg.eigvals(st.structural_state_space(model.params)[0]).imag))
    class Structural:  # the structure alone, in the AeroelasticModel layout
        a_s = st.structural_state_space(model.params)[0]
    scaled = closed_loop.frequency_scaled_model(Structural(), 1.1)
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(scaled.a_s).imag)), 1.1 * nominal, rtol=1e-12)


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_open_loop_flutter_speed_scales_with_the_structural_frequencies(factor):
    # All structural frequencies times f (tau and v* nominal) is the same section at a time
    # scale 1/f, so the open-loop flutter v* scales exactly by f: an independent check of the
    # +-10 % robustness plant.
    from flutter_sim.aeroelastic import build_model
    from flutter_controller.compensator import zero_compensator
    model = build_model(structure.preset("karpel1981"), "plain", 0.0)
    open_loop = find_flutter(lambda v: model.state_matrices(v)[0], 0.05, 2.0, mu=model.params.mu)
    limit = closed_loop.detuned_flutter(model, zero_compensator(("pitch",), 1.0, 0.1), open_loop, factor)
    # The floor of this comparison, measured: at factor 1 (nothing scaled) the zero-compensator
    # loop and the open-loop search differ by 5.5e-6; at 0.9 / 1.1 by 1.06e-5 / 1.15e-5 on one
    # machine's BLAS (1e-5 passed on another). A wrong scaling moves the speed by percents.
    assert limit.speed == pytest.approx(factor * open_loop.flutter_speed, rel=5e-5)
