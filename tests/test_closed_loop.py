"""Closed-loop flutter of the LQG loop: synthetic plant checks, then karpel1981 for every flap."""
import numpy as np
import pytest

from flutter_sim import flaps, structure
from flutter_sim.flutter import find_flutter
from flutter_controller import closed_loop, lqg
from test_plant import QuasiSteadyModel


def spectral_abscissa(matrix):
    return np.max(np.linalg.eigvals(matrix).real)


@pytest.fixture(scope="module")
def synthetic():
    model = QuasiSteadyModel()
    open_loop = find_flutter(lambda v: model.state_matrices(v)[0], 0.05, 2.0, mu=model.params.mu)
    return model, open_loop, closed_loop.closed_loop_flutter(model, open_loop)


def test_stability_limit_of_the_open_loop_is_find_flutter(synthetic):
    model, open_loop, _ = synthetic
    limit = closed_loop.stability_limit(lambda v: model.state_matrices(v)[0], 0.05, 2.0, model.n_states)
    assert limit.speed == pytest.approx(open_loop.flutter_speed, rel=1e-5)
    assert limit.mode == open_loop.unstable_mode
    assert abs(limit.eigenvalue.imag) == pytest.approx(open_loop.frequency_ratio, rel=1e-4)


def check_limit(model, result):
    """The fixed-design loop is stable at v*_d and just below its limit, unstable just above."""
    design = lqg.design_for_model(model, result.design_speed)
    assert spectral_abscissa(design.closed_loop_matrix()) < 0
    v_fc = result.fixed.speed
    assert spectral_abscissa(closed_loop.fixed_closed_loop_matrix(model, design, 0.999 * v_fc)) < 0
    assert spectral_abscissa(closed_loop.fixed_closed_loop_matrix(model, design, 1.001 * v_fc)) > 0
    v_f = result.open_loop.flutter_speed
    assert v_fc > v_f
    assert result.increase_percent_fixed == pytest.approx(100 * (v_fc / v_f - 1))
    # Scheduled: stable at every scanned speed (separation), hence at least as high as fixed.
    if result.scheduled.speed is None:
        for v in np.linspace(result.design_speed, result.scheduled.searched_up_to, 5):
            assert spectral_abscissa(closed_loop.scheduled_closed_loop_matrix(model, v)) < 0
        assert result.scheduled.searched_up_to >= v_fc
    else:
        assert result.scheduled.speed >= v_fc


def test_synthetic_closed_loop_flutter(synthetic):
    model, _, result = synthetic
    check_limit(model, result)


def test_scheduled_loop_has_the_regulator_and_filter_poles(synthetic):
    model, open_loop, _ = synthetic
    v = 1.3 * open_loop.flutter_speed
    design = lqg.design_for_model(model, v)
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
