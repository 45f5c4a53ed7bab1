"""Euler kernels and the steady solver: conservation, symmetry, smoothing, lift, divergence."""
import numpy as np
import pytest

from flutter_sim.aero.euler import kernels
from flutter_sim.aero.euler.grid import make_grid
from flutter_sim.aero.euler.solver import EulerFlow, SchemeSettings, conserved
from flutter_sim.errors import InputError


@pytest.fixture(scope="module")
def g0():
    return make_grid("G0")


def test_uniform_flow_has_no_interior_residual(g0):
    flow = EulerFlow(g0, 0.5, 3.0)
    residual = flow.residual()
    # interior cells (the wall row sees the impermeable wall) balance to round-off
    assert np.abs(residual[:, 1:, :]).max() < 1e-13
    assert np.abs(residual[:, 0, 2]).max() > 1e-6   # the wall does act


def test_residual_is_mirror_symmetric(g0):
    flow = EulerFlow(g0, 0.5, 0.0)
    rng = np.random.default_rng(1)
    base = flow.w * (1.0 + 0.01 * rng.standard_normal(flow.w.shape))
    flow.w = np.ascontiguousarray(base)
    forward = flow.residual()
    mirrored = base[::-1].copy()
    mirrored[:, :, 2] *= -1.0
    flow.w = np.ascontiguousarray(mirrored)
    back = flow.residual()[::-1].copy()
    back[:, :, 2] *= -1.0
    np.testing.assert_allclose(back, forward, atol=1e-12)


@pytest.mark.parametrize("n", [7, 12])
def test_residual_smoothing_solves_the_tridiagonal_systems(n):
    eps = 0.6
    rhs = np.random.default_rng(n).random((n, 5, 4))
    cyclic = (np.diag(np.full(n, 1 + 2 * eps)) + np.diag(np.full(n - 1, -eps), 1)
              + np.diag(np.full(n - 1, -eps), -1))
    open_ends = cyclic.copy()
    cyclic[0, -1] = cyclic[-1, 0] = -eps
    open_ends[0, 0] = open_ends[-1, -1] = 1 + eps
    x = rhs.copy()
    kernels._smooth_periodic(x, eps)
    np.testing.assert_allclose(np.einsum("ab,bjk->ajk", cyclic, x), rhs, atol=1e-13)
    y = rhs.transpose(1, 0, 2).copy()
    kernels._smooth_lines_j(y, eps)
    np.testing.assert_allclose(np.einsum("ab,jbk->jak", open_ends, y), rhs.transpose(1, 0, 2), atol=1e-13)


def test_steady_lift_on_the_coarse_grid_near_vassberg_jameson(g0):
    # V&J 2010 grid-converged FLO82: C_l = 0.180346 at Mach 0.5, alpha 1.25 deg; the 2,560-cell
    # test grid is expected within 2 % (G1/G2/G3 in docs/validation/euler.md).
    flow = EulerFlow(g0, 0.5, 1.25)
    history = flow.solve_steady(max_iterations=1500, residual_drop=1e-12)
    assert history[-1] < 1e-2 * history[0]
    coefficients = flow.steady_coefficients()
    assert coefficients["cl"] == pytest.approx(0.180346, rel=0.02)
    assert abs(coefficients["cd"]) < 3e-3        # subsonic: only numerical drag


def test_symmetric_flow_has_no_lift(g0):
    flow = EulerFlow(g0, 0.5, 0.0)
    flow.solve_steady(max_iterations=300)
    assert abs(flow.steady_coefficients()["cl"]) < 1e-9


def test_divergence_names_mach_grid_and_iteration(g0):
    flow = EulerFlow(g0, 0.8, 0.0, SchemeSettings(cfl=60.0, smoothing=0.0))
    with pytest.raises(InputError, match=r"diverged .* Mach 0.8, grid G0, steady iteration \d+"):
        flow.solve_steady(max_iterations=500)


def test_low_mach_single_grid_diverges_and_the_multigrid_default_converges(g0):
    # The measured cause of the single grid's Mach 0.3 divergence (solver.py's low-Mach note):
    # smoothing across the grid lines lets an acoustic mode grow; multigrid damps it.
    single = EulerFlow(g0, 0.3, 0.0, SchemeSettings(multigrid_levels=1))
    history = single.solve_steady(max_iterations=1500, residual_drop=1e-12)
    assert history[-1] > 0.1 * history[0] and history[-1] > 30 * history[:500].min()
    default = EulerFlow(g0, 0.3, 0.0)
    history = default.solve_steady(max_iterations=1500, residual_drop=1e-8)
    assert history[-1] <= 1e-8 * history[0] and len(history) < 1000
    assert abs(default.steady_coefficients()["cd"]) < 2e-3   # subsonic: only numerical drag


def test_single_grid_scheme_keys_the_caches_as_before_multigrid():
    # The single-grid scheme (every result before multigrid) keeps its cache keys; the
    # multigrid default keys its own.
    before = {"k2": 0.5, "k4": 1.0 / 32.0, "cfl": 4.0, "smoothing": 0.4}
    assert SchemeSettings(multigrid_levels=1).as_dict() == before
    multigrid = {"multigrid_levels": 4, "steady_correction": 0.5, "dual_time_correction": 0.6}
    assert SchemeSettings().as_dict() == dict(before, **multigrid)
    assert SchemeSettings(normal_smoothing=0.0).as_dict() == dict(before, normal_smoothing=0.0, **multigrid)
    assert SchemeSettings.from_dict(SchemeSettings().as_dict()) == SchemeSettings()


def test_iterations_on_a_fine_grid_reuse_the_memory_they_free():
    # glibc's default handed the cycle's grid-sized temporaries back to the kernel and faulted
    # them in again every cycle (measured without the setting: G2 1,250-1,300 page faults per
    # cycle, G3 19,000).
    import resource

    from flutter_sim.aero.euler.solver import retain_freed_memory

    flow = EulerFlow(make_grid("G2"), 0.5, 1.25)
    assert retain_freed_memory()
    for _ in range(3):   # compilation and the heap's growth to its working size
        flow.iterate()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        flow.iterate()
    faults_per_cycle = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5
    assert faults_per_cycle < 100
