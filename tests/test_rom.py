"""ROM machinery against systems with known coefficients, scipy's Tustin, and the vortex solver."""
import numpy as np
import pytest
from scipy import signal

from flutter_sim import rom
from flutter_sim.flaps import FLAP_KINDS
from flutter_sim.structure import preset


class ArmaSource:
    """Synthetic training source: a known discrete MIMO ARMA (na = 2, nb = 3)."""

    ds = 0.05

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        self.arma_a = np.stack([0.5 * np.eye(3) + 0.05 * rng.standard_normal((3, 3)),
                                -0.2 * np.eye(3) + 0.05 * rng.standard_normal((3, 3))])
        self.arma_b = rng.standard_normal((3, 3, 3))
        self.seed = seed
        self.calls = 0

    def simulate(self, motion):
        # Independent of rom.py: the ARMA recursion written out directly.
        self.calls += 1
        u = motion.displacement
        y = np.zeros_like(u)
        for k in range(len(u)):
            for i, a_i in enumerate(self.arma_a, start=1):
                if k - i >= 0:
                    y[k] += a_i @ y[k - i]
            for i, b_i in enumerate(self.arma_b):
                if k - i >= 0:
                    y[k] += b_i @ u[k - i]
        return y

    def settings(self):
        return {"kind": "synthetic-arma", "seed": self.seed, "ds": self.ds}


SMALL_GRID = rom.TrainingSettings(na_grid=(1, 2, 3), nb_grid=(2, 3, 4))


def test_training_motion_is_shifted_3211_on_the_velocity():
    settings = rom.TrainingSettings()
    ds = 0.1
    motion = rom.training_motion(ds, settings)
    unit = int(round(settings.pulse_length / ds))
    velocity = np.diff(motion.displacement, axis=0) / ds  # exact: displacement is piecewise linear
    for j in range(3):
        level = velocity[:, j] / settings.rate_amplitudes[j]
        start = int(np.argmax(level != 0.0))
        assert start == j * int(round(settings.dof_shift / ds))
        expected = np.repeat([1.0, -1.0, 1.0, -1.0], [3 * unit, 2 * unit, unit, unit])
        np.testing.assert_allclose(level[start:start + 7 * unit], expected, atol=1e-9)
        assert np.all(np.abs(level[start + 7 * unit:]) < 1e-9)
    assert np.abs(motion.displacement[:, 1:]).max() < np.radians(2.0)


def test_backward_rate_is_third_order():
    # Exact for cubics (after the start-up samples), error ~ ds^3 on a sine.
    s = np.arange(200) * 0.1
    cubic = (0.3 * s ** 3 - s ** 2 + 2.0 * s)[:, None]
    np.testing.assert_allclose(rom.backward_rate(cubic, 0.1)[3:, 0], (0.9 * s ** 2 - 2 * s + 2)[3:], rtol=1e-9)
    errors = [np.abs(rom.backward_rate(np.sin(np.arange(400) * ds)[:, None], ds)[3:, 0]
                     - np.cos(np.arange(400) * ds)[3:]).max() for ds in (0.1, 0.05)]
    assert 7.0 < errors[0] / errors[1] < 9.0


def test_validation_motion_rate_is_derivative_and_starts_at_rest():
    motion = rom.validation_motion(0.01)
    numeric = np.gradient(motion.displacement, 0.01, axis=0)
    np.testing.assert_allclose(motion.rate[1:-1], numeric[1:-1], atol=2e-6)
    assert np.all(motion.displacement[0] == 0.0) and np.all(motion.rate[0] == 0.0)


def test_fit_arma_recovers_known_coefficients():
    source = ArmaSource()
    motion = rom.training_motion(source.ds)
    arma_a, arma_b = rom.fit_arma(motion.displacement, source.simulate(motion), 2, 3)
    np.testing.assert_allclose(arma_a, source.arma_a, atol=1e-8)
    np.testing.assert_allclose(arma_b, source.arma_b, atol=1e-6)


def test_realization_reproduces_the_arma_recursion():
    source = ArmaSource(seed=4)
    motion = rom.validation_motion(source.ds)
    y = rom.simulate_discrete(*rom.arma_state_space(source.arma_a, source.arma_b), motion.displacement)
    np.testing.assert_allclose(y, source.simulate(motion), rtol=1e-10, atol=1e-12)


def test_inverse_tustin_undoes_scipy_bilinear():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((5, 5)) - 4.0 * np.eye(5)
    b, c, d = rng.standard_normal((5, 3)), rng.standard_normal((3, 5)), rng.standard_normal((3, 3))
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), 0.05, method="bilinear")
    for got, expected in zip(rom.bilinear_to_continuous(ad, bd, cd, dd, 0.05), (a, b, c, d)):
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-10)


def test_build_rom_selects_orders_on_held_out_input():
    source = ArmaSource()
    model = rom.build_rom(source, SMALL_GRID)
    # Any grid order at least the true (2, 3) reproduces the held-out response exactly.
    assert model.na >= 2 and model.nb >= 3
    assert np.all(model.validation_nrmse < 1e-8)
    too_small = model.order_errors[(model.order_errors[:, 0] < 2) | (model.order_errors[:, 1] < 3)]
    assert np.all(too_small[:, 2] > 1e-6)


def test_structural_time_scales_the_frequency_axis():
    model = rom.build_rom(ArmaSource(), SMALL_GRID)
    v_star, mu = 0.4, 30.0
    factor = v_star * np.sqrt(mu)
    omega = np.array([0.1, 0.7, 2.0])  # omega / omega_alpha, tau time
    g_tau = rom.frequency_response(*model.structural_time(v_star, mu), omega)
    g_s = rom.frequency_response(*model.continuous(), omega / factor)  # k = omega / (v* sqrt(mu))
    np.testing.assert_allclose(g_tau, g_s, rtol=1e-10)


def test_cache_reuses_and_rebuilds_on_changed_settings(tmp_path):
    source = ArmaSource()
    first = rom.cached_rom(source, SMALL_GRID, directory=tmp_path)
    calls = source.calls
    again = rom.cached_rom(source, SMALL_GRID, directory=tmp_path)
    assert source.calls == calls  # loaded, not simulated
    np.testing.assert_array_equal(again.arma_a, first.arma_a)
    assert again.settings["format"] == rom.ROM_FORMAT_VERSION
    changed = rom.TrainingSettings(na_grid=(1, 2), nb_grid=(2, 3))
    rom.cached_rom(source, changed, directory=tmp_path)
    assert source.calls > calls
    assert len(list(tmp_path.glob("rom-*.npz"))) == 2


def test_concurrent_requests_for_a_missing_rom_build_it_once(tmp_path):
    import threading

    one_build = ArmaSource()
    reference = rom.cached_rom(one_build, SMALL_GRID, directory=tmp_path / "reference")
    source, results = ArmaSource(), []
    requests = [threading.Thread(target=lambda: results.append(rom.cached_rom(source, SMALL_GRID, directory=tmp_path)))
                for _ in range(3)]
    for request in requests:
        request.start()
    for request in requests:
        request.join()
    # One build (as many source simulations as a single build), the other two loaded it.
    assert len(results) == 3 and source.calls == one_build.calls > 0
    for result in results:
        np.testing.assert_array_equal(result.arma_a, reference.arma_a)


@pytest.fixture(scope="session")
def karpel_roms():
    return rom.get_roms(preset("karpel1981"), FLAP_KINDS, mach=0.0, progress=False)


@pytest.mark.parametrize("kind", FLAP_KINDS)
def test_vortex_rom_reproduces_solver_on_held_out_input(karpel_roms, kind):
    model = karpel_roms[kind]
    assert model.validation_nrmse.shape == (3,)
    assert np.all(model.validation_nrmse < 0.01), model.validation_nrmse
    # Recompute the held-out error independently of the stored value.
    source = rom.training_source(preset("karpel1981"), kind)
    held_out = rom.validation_motion(source.ds, rom.TrainingSettings())
    y_rom = rom.simulate_discrete(*model.discrete(), held_out.displacement)
    np.testing.assert_allclose(rom.nrmse(source.simulate(held_out), y_rom), model.validation_nrmse, rtol=1e-6)


def test_plain_flap_rom_matches_theodorsen(karpel_roms):
    # Independent reference: exact incompressible loads (NACA 496) of the plain flap.
    from flutter_sim.aero.theodorsen import harmonic_loads
    p = preset("karpel1981")
    response = rom.frequency_response(*karpel_roms["plain"].continuous(), [0.1, 0.234, 0.5])
    for g, k in zip(response, [0.1, 0.234, 0.5]):
        exact = harmonic_loads(k, p.a, p.hinge_c)
        assert np.abs(g - exact).max() / np.abs(exact).max() < 0.03
