"""Dual time stepping: geometric conservation on moving/deforming grids, transpiration vs ALE."""
import numpy as np
import pytest

from flutter_sim.aero.euler.grid import make_grid
from flutter_sim.aero.euler.motion import SectionKinematics, flap_blending, flap_deformed_nodes
from flutter_sim.aero.euler.solver import EulerFlow, grid_metrics
from flutter_sim.aero.euler.unsteady import UnsteadyRun
from flutter_sim.errors import InputError


def _bdf2_density_residual(run, flow):
    """Density residual of the (uniform) state at level n+1, interior cells, per unit area."""
    spatial = flow.residual()[:, :, 0]
    temporal = (3.0 * flow.vol * flow.w[:, :, 0] - 4.0 * run.vol_n * run.w_n[:, :, 0]
                + run.vol_nm1 * run.w_nm1[:, :, 0]) / (2.0 * run.dt)
    return ((spatial + temporal) / flow.vol)[:, 2:-2]


@pytest.mark.parametrize("order, flap_deg", [(1, 10.0), (3, 10.0), (4, 30.0)])
def test_free_stream_preserved_on_moving_and_deforming_grid(order, flap_deg):
    """100 BDF2 steps of large pitch, plunge and flap motion (rigid + deforming ALE grid):
    the uniform flow's density residual stays at round-off away from the wall and far field."""
    flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
    run = UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, order), dt=0.05, mode="ale")
    worst = 0.0
    for n in range(1, 101):
        s = 0.05 * n
        xi = np.array([0.05 * np.sin(0.7 * s), np.radians(5.0) * np.sin(s), np.radians(flap_deg) * np.sin(1.3 * s)])
        run._set_motion(xi, np.zeros(3))
        worst = max(worst, np.abs(_bdf2_density_residual(run, flow)).max())
        # advance the levels (the state stays uniform: this isolates the geometric terms)
        run.w_nm1, run.w_n = run.w_n, flow.w.copy()
        run.vol_nm1, run.vol_n = run.vol_n, flow.vol.copy()
        run.x_prev, run.y_prev, run.swept_prev = run._pending
    assert worst <= 1e-12
    # the same motion without the swept-area fluxes is far from conservative (the test can fail)
    flow.gi[:] = 0.0
    flow.gj[:] = 0.0
    assert np.abs(_bdf2_density_residual(run, flow)).max() > 1e-6


@pytest.mark.parametrize("grid_name", ["G0", "G1"])
@pytest.mark.parametrize("order", [1, 4])
def test_large_flap_deflection_keeps_every_cell_area_positive(grid_name, order):
    """+-30 deg of plain flap and of morph4 (which folded 2 trailing-edge cells of G0 at 23-25
    deg when each node was carried by its wall node's displacement): every cell keeps more
    than 20 % of its rest area (measured: plain 0.61 on G0 and 0.23 on G1, the cells at the
    hinge; morph4 0.69 on both), and the wall nodes sit exactly where the kinematics put them."""
    grid = make_grid(grid_name)
    kin = SectionKinematics(-0.4, 0.6, order)
    rest_area = grid_metrics(grid.x, grid.y)[4]
    blend = flap_blending(grid.x, grid.y)
    for beta in np.radians([30.0, -30.0]):
        x, y = flap_deformed_nodes(kin, grid.x, grid.y, blend, beta)
        assert (grid_metrics(x, y)[4] / rest_area).min() > 0.2
        xw, yw = kin.displaced(grid.x[:, 0], grid.y[:, 0], (0.0, 0.0, beta))
        assert np.abs(x[:, 0] - xw).max() < 1e-14 and np.abs(y[:, 0] - yw).max() < 1e-14
    # at rest the grid is exactly the rest grid (a plain flap's rotation by 0 is not, at round-off)
    x, y = flap_deformed_nodes(kin, grid.x, grid.y, blend, 0.0)
    np.testing.assert_array_equal(x, grid.x)
    np.testing.assert_array_equal(y, grid.y)


def test_transpiration_agrees_with_ale_for_a_small_pitch_ramp():
    """A 0.001 rad pitch ramp at Mach 0.5 on the test grid: the linearized wall condition on the
    fixed grid and the rigidly pitching grid give close load histories (measured on this
    2,560-cell grid: largest differences 6.5 % (C_l), 8.9 % (C_m), 12 % (C_beta) of the peak
    loads, at the start of the ramp; harmonic comparisons on G1 in docs/validation/euler.md)."""
    base = EulerFlow(make_grid("G0"), 0.5, 0.0)
    base.solve_steady(max_iterations=1500)
    histories = {}
    for mode in ("transpiration", "ale"):
        flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
        flow.w = base.w.copy()
        run = UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, 1), dt=0.1, mode=mode)
        ds = run.dt * flow.mach / 0.5 / 1.0089304115 * 1.0   # s = M t / b
        amplitude, ramp = 1e-3, 16
        rows = []
        for n in range(1, 33):
            t = min(n / ramp, 1.0)   # C2 ramp: ALE's BDF2 grid velocity and the exact rate agree
            alpha = amplitude * (10 * t**3 - 15 * t**4 + 6 * t**5)
            rate = amplitude * (30 * t**2 - 60 * t**3 + 30 * t**4) / (ramp * ds)
            rows.append(run.step([0.0, alpha, 0.0], [0.0, rate, 0.0]))
        histories[mode] = np.array(rows)
    transpiration, ale = histories["transpiration"], histories["ale"]
    assert transpiration[-1, 0] > 0.0          # nose up -> lift up
    scale = np.abs(transpiration).max(axis=0)
    deviation = np.abs(ale - transpiration).max(axis=0) / scale
    assert deviation[0] < 0.08 and deviation[1] < 0.12 and deviation[2] < 0.15


def test_unknown_motion_mode():
    flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
    with pytest.raises(InputError, match="unknown motion mode 'rigid'"):
        UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, 1), dt=0.1, mode="rigid")


def test_training_amplitudes_stay_linear_at_mach_08():
    """Halving the amplitude of a pitch ramp to 0.009 rad (the 3211 training's peak pitch)
    changes the normalized loads by < 1 % of their peaks (measured: 0.01-0.03 %)."""
    base = EulerFlow(make_grid("G0"), 0.8, 0.0)
    base.solve_steady(max_iterations=1500)
    normalized = []
    for amplitude in (0.009, 0.0045):
        flow = EulerFlow(make_grid("G0"), 0.8, 0.0)
        flow.w = base.w.copy()
        run = UnsteadyRun(flow, SectionKinematics(-0.4, 0.6, 1), dt=0.1, mode="transpiration")
        ds, ramp = run.dt * flow.mach / 0.5044652057, 16
        rows = []
        for n in range(1, 33):
            t = min(n / ramp, 1.0)
            rows.append(run.step([0.0, amplitude * (10 * t**3 - 15 * t**4 + 6 * t**5), 0.0],
                                 [0.0, amplitude * (30 * t**2 - 60 * t**3 + 30 * t**4) / (ramp * ds), 0.0]))
        normalized.append(np.array(rows) / amplitude)
    change = np.abs(normalized[0] - normalized[1]).max(axis=0) / np.abs(normalized[1]).max(axis=0)
    assert np.all(change < 0.01)


@pytest.mark.parametrize("mode", ["ale", "transpiration"])
def test_a_run_resumed_from_a_checkpoint_goes_on_bit_for_bit(tmp_path, mode):
    """Eight steps of a pitch-and-flap motion in one run, against four, a checkpoint on disk, and
    four more in a new run of a new flow (another process's view): the same loads to the last bit."""
    base = EulerFlow(make_grid("G0"), 0.5, 0.0)
    base.solve_steady(max_iterations=300)
    kinematics = SectionKinematics(-0.4, 0.6, 3)
    steps = [([0.0, 2e-3 * n, 1e-3 * n], [0.0, 2e-3, 1e-3]) for n in range(1, 9)]

    def new_run():
        flow = EulerFlow(make_grid("G0"), 0.5, 0.0)
        flow.w = base.w.copy()
        return UnsteadyRun(flow, kinematics, dt=0.1, mode=mode)

    straight = new_run()
    expected = np.array([straight.step(xi, rate) for xi, rate in steps])
    first = new_run()
    head = np.array([first.step(xi, rate) for xi, rate in steps[:4]])
    path = str(tmp_path / "run.npz")
    first.save_checkpoint(path, "pitch-and-flap", loads=head)
    second = new_run()
    assert second.load_checkpoint(path, "another run") is None and second.step_index == 0
    extra = second.load_checkpoint(path, "pitch-and-flap")
    np.testing.assert_array_equal(extra["loads"], expected[:4])
    tail = np.array([second.step(xi, rate) for xi, rate in steps[4:]])
    np.testing.assert_array_equal(tail, expected[4:])
    assert second.inner_counts == straight.inner_counts
