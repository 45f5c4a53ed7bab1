"""Flap camber lines and mode shapes against their defining formulas (physics-notes)."""
import numpy as np
import pytest

from flutter_sim import flaps
from flutter_sim.errors import InputError

C_HINGE = 0.6  # semichords aft of mid-chord (hinge at 80 % chord)


def test_kinds_and_orders():
    assert flaps.FLAP_KINDS == ("plain", "morph2", "morph3", "morph4")
    assert [flaps.flap_order(k) for k in flaps.FLAP_KINDS] == [1, 2, 3, 4]
    assert flaps.resolve_flap_kinds("all") == list(flaps.FLAP_KINDS)
    assert flaps.resolve_flap_kinds("morph3") == ["morph3"]
    with pytest.raises(InputError, match="flap kind"):
        flaps.resolve_flap_kinds("morph5")
    with pytest.raises(InputError):
        flaps.mode_shape(0.0, 1.0, 2)
    with pytest.raises(InputError):
        flaps.mode_shape(0.0, 0.5, 0)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_mode_shape_hinge_and_trailing_edge(order):
    length = 1.0 - C_HINGE
    x_ahead = np.linspace(-1.0, C_HINGE, 20)
    np.testing.assert_array_equal(flaps.mode_shape(x_ahead, C_HINGE, order), 0.0)
    # Same trailing-edge displacement l beta for every order.
    assert flaps.mode_shape(1.0, C_HINGE, order) == pytest.approx(length)
    x_mid = C_HINGE + 0.5 * length
    assert flaps.mode_shape(x_mid, C_HINGE, order) == pytest.approx(length * 0.5**order)


def test_plain_flap_is_rigid_rotation_about_hinge():
    x = np.linspace(C_HINGE, 1.0, 11)
    np.testing.assert_allclose(flaps.mode_shape(x, C_HINGE, 1), x - C_HINGE)
    np.testing.assert_allclose(flaps.mode_slope(x[1:], C_HINGE, 1), 1.0)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_mode_slope_is_derivative_of_mode_shape(order):
    x = np.linspace(-0.9, 0.999, 400)
    x = x[np.abs(x - C_HINGE) > 1e-3]  # the plain flap's kink
    step = 1e-6
    numeric = (flaps.mode_shape(x + step, C_HINGE, order) - flaps.mode_shape(x - step, C_HINGE, order)) / (2 * step)
    np.testing.assert_allclose(flaps.mode_slope(x, C_HINGE, order), numeric, atol=1e-6)


def test_morphing_flaps_are_smooth_at_hinge_and_curvature_grows_with_order():
    just_aft = C_HINGE + 1e-9
    assert flaps.mode_slope(just_aft, C_HINGE, 1) == 1.0
    for order in (2, 3, 4):
        assert flaps.mode_slope(just_aft, C_HINGE, order) < 1e-6
    # Trailing-edge curvature n (n - 1) / l grows with n.
    x = np.array([1.0 - 2e-4, 1.0 - 1e-4, 1.0])
    curvature = [np.diff(flaps.mode_shape(x, C_HINGE, n), 2)[0] / 1e-8 for n in (2, 3, 4)]
    assert curvature[0] < curvature[1] < curvature[2]


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_camber_line_formula(order):
    x = np.linspace(0.0, 1.0, 101)
    beta = np.radians(15.0)
    x_hinge = 0.8
    length = 1.0 - x_hinge
    expected = np.where(x > x_hinge, -length * np.tan(beta) * (np.clip(x - x_hinge, 0, None) / length) ** order, 0.0)
    np.testing.assert_allclose(flaps.camber_line(x, beta, x_hinge, order), expected, atol=1e-15)


def test_surface_thickness_normal_to_camber_line():
    x = np.linspace(0.0, 1.0, 201)
    beta = np.radians(15.0)
    upper, lower = flaps.naca0012_surface(x, beta, 0.8, 3)
    camber = flaps.camber_line(x, beta, 0.8, 3)
    np.testing.assert_allclose(0.5 * (upper[1] + lower[1]), camber, atol=1e-15)
    np.testing.assert_allclose(0.5 * (upper[0] + lower[0]), x, atol=1e-15)
    # Undeflected NACA 0012: 12 % maximum thickness near 30 % chord.
    upper0, lower0 = flaps.naca0012_surface(x, 0.0, 0.8, 3)
    assert np.max(upper0[1] - lower0[1]) == pytest.approx(0.12, abs=2e-4)
    assert x[np.argmax(upper0[1] - lower0[1])] == pytest.approx(0.30, abs=0.01)


def test_plot_flap_shapes_writes_png(tmp_path):
    path = tmp_path / "flaps.png"
    flaps.plot_flap_shapes(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
