"""Implicit dual time stepping of the moving section: transpiration or ALE.

Physical time: second-order backward differences (BDF2). Each physical step is converged in
pseudo time by the five-stage scheme of `kernels.pseudo_iteration` (local steps, residual
smoothing, the 3/(2 dt) term point-implicit) until the RMS density residual has dropped by
`inner_drop` below its value at the first inner iteration, within [min_inner, max_inner]
iterations; the step starts from the linear extrapolation of the last two levels.

Motion modes:

* ``transpiration``: the grid stays fixed; the wall condition (u - V_wall) . S_moved = 0 is
  linearized onto the rest surface: the wall face carries the normal flux V_wall . S - u . dS
  with dS the change of its area vector by the (linear) displacement. Loads from the wall
  pressure on the displaced faces. Valid for small motions; the fast option.
* ``ale``: the grid moves rigidly with pitch and plunge and deforms with the flap (plain: the
  flap surface rotates about the hinge; morphing: the camber line is added), interior nodes
  following with a raised-cosine weight over one chord of arc length along the grid line
  (`motion.flap_deformed_nodes`: plain, the wall node's displacement; morphing, the camber
  line at the node's own abscissa, which keeps large deflections from folding cells).
  Face grid-velocity fluxes g = (3 A_{n,n+1} - A_{n-1,n}) / (2 dt) from the
  exactly swept areas A, so the discrete geometric conservation law of BDF2 holds:
  (3 V^{n+1} - 4 V^n + V^{n-1}) / (2 dt) = sum of g over the cell's faces (free stream is
  preserved to round-off on moving and deforming grids).

The far-field point vortex stays at the steady circulation: the vorticity shed by the
motion remains inside the 100-chord domain over a training record, so the circulation
around the far-field boundary does not change (Kelvin).
"""
import copy
import os
from dataclasses import dataclass, asdict

import numpy as np

from flutter_sim.cache_files import UNREADABLE_NPZ_ERRORS
from flutter_sim.errors import InputError

from .kernels import GAMMA
from .motion import SEMICHORD, SectionKinematics, flap_blending, flap_deformed_nodes, swept_face_areas


@dataclass(frozen=True)
class DualTimeSettings:
    """Inner-iteration control of one physical time step.

    Attributes
    ----------
    inner_drop : float
        Required drop of the RMS density residual within a physical step.
    min_inner, max_inner : int
        Bounds of the number of pseudo-time iterations per physical step.
    """

    inner_drop: float = 1e-2
    min_inner: int = 4
    max_inner: int = 40

    def as_dict(self):
        return asdict(self)


class UnsteadyRun:
    """Time marching of a converged steady flow under a prescribed section motion.

    Parameters
    ----------
    flow : EulerFlow
        Converged steady flow (its state is advanced in place).
    kinematics : SectionKinematics
    dt : float
        Physical time step [nominal chords / a_inf].
    mode : {"transpiration", "ale"}
    settings : DualTimeSettings
    """

    def __init__(self, flow, kinematics: SectionKinematics, dt, mode="transpiration",
                 settings=DualTimeSettings()):
        if mode not in ("transpiration", "ale"):
            raise InputError(f"unknown motion mode {mode!r}; expected transpiration or ale")
        self.flow, self.kin, self.dt, self.mode, self.settings = flow, kinematics, float(dt), mode, settings
        self.x0, self.y0 = flow.x.copy(), flow.y.copy()
        self.xw0, self.yw0 = self.x0[:, 0].copy(), self.y0[:, 0].copy()
        self.s0x, self.s0y = flow.sxj[:, 0].copy(), flow.syj[:, 0].copy()
        self.wall_modes = kinematics.modes(self.xw0, self.yw0)        # (3, 2, ni) at wall nodes
        self.w_n, self.w_nm1 = flow.w.copy(), flow.w.copy()
        self.vol_n, self.vol_nm1 = flow.vol.copy(), flow.vol.copy()
        self.swept_prev = None
        self.x_prev, self.y_prev = self.x0, self.y0
        if mode == "ale":
            self.blend = flap_blending(self.x0, self.y0)
        self.step_index = 0
        self.inner_counts = []
        self.base_loads = self.loads(np.zeros(3))

    # ---- geometry of the moved section -------------------------------------------------
    def _wall_nodes_linear(self, xi):
        disp = np.tensordot(xi, self.wall_modes, axes=1)               # (2, ni)
        return self.xw0 + disp[0], self.yw0 + disp[1]

    def _ale_nodes(self, xi):
        h_over_b, alpha, beta = xi
        # flap deformation of the rest grid (motion.flap_deformed_nodes)
        x, y = flap_deformed_nodes(self.kin, self.x0, self.y0, self.blend, beta)
        # rigid pitch and plunge of the whole grid
        ca, sa = np.cos(alpha), np.sin(alpha)
        dx = x - self.kin.x_ea
        return self.kin.x_ea + ca * dx + sa * y, -sa * dx + ca * y - h_over_b * SEMICHORD

    def _set_motion(self, xi, rate):
        flow = self.flow
        if self.mode == "transpiration":
            xw, yw = self._wall_nodes_linear(xi)
            xp, yp = np.append(xw, xw[0]), np.append(yw, yw[0])
            flow.dsx = np.ascontiguousarray(-np.diff(yp) - self.s0x)
            flow.dsy = np.ascontiguousarray(np.diff(xp) - self.s0y)
            vx, vy = self.wall_face_velocity(rate)
            flow.wall_flux = np.ascontiguousarray(vx * self.s0x + vy * self.s0y)
            return
        x, y = self._ale_nodes(xi)
        swept_i, swept_j = swept_face_areas(self.x_prev, self.y_prev, x, y)
        if self.swept_prev is None:
            self.swept_prev = (np.zeros_like(swept_i), np.zeros_like(swept_j))
        flow.set_geometry(x, y)
        flow.gi = np.ascontiguousarray((3.0 * swept_i - self.swept_prev[0]) / (2.0 * self.dt))
        flow.gj = np.ascontiguousarray((3.0 * swept_j - self.swept_prev[1]) / (2.0 * self.dt))
        self._pending = (x, y, (swept_i, swept_j))

    def wall_face_velocity(self, rate):
        """Velocity (vx, vy) [a_inf] of the rest wall faces (mean of their two nodes) for the rate
        [d(h/b)/ds, d alpha/ds, d beta/ds] of the section's modes."""
        speed = np.tensordot(rate, self.wall_modes, axes=1) * (self.flow.mach / SEMICHORD)  # (2, ni) at nodes
        return 0.5 * (speed[0] + np.roll(speed[0], -1)), 0.5 * (speed[1] + np.roll(speed[1], -1))

    # ---- loads --------------------------------------------------------------------------
    def wall_forces(self, xi):
        """Pressure forces on the wall faces of the current state at displacement xi.

        Returns
        -------
        ndarray, shape (4, ni)
            [f_x, f_y, x, y] per wall face: the force (pressure minus free-stream pressure
            times the face's area vector, nominal units) and the face mid-point.
        """
        return self.pressure_forces(self.flow.wall_pressure() - 1.0 / GAMMA, xi)

    def pressure_forces(self, dp, xi):
        """`wall_forces` of a pressure difference dp (ni,) per wall face at displacement xi (the
        wall where the motion puts it: transpiration's linearized nodes, ALE's moved grid)."""
        if self.mode == "transpiration":
            xw, yw = self._wall_nodes_linear(xi)
        else:
            xw, yw = self.flow.x[:, 0], self.flow.y[:, 0]
        xp, yp = np.append(xw, xw[0]), np.append(yw, yw[0])
        sx, sy = -np.diff(yp), np.diff(xp)
        return np.array([-dp * sx, -dp * sy, 0.5 * (xp[1:] + xp[:-1]), 0.5 * (yp[1:] + yp[:-1])])

    def coefficients(self, forces, xi):
        """[C_l, C_m about the elastic axis, C_beta] of wall forces (`wall_forces`) at xi, with
        this run's elastic axis and flap mode."""
        fx, fy, xm, ym = forces
        h_over_b, alpha, _ = xi
        b = SEMICHORD
        q = 0.5 * self.flow.mach**2
        x_ea, y_ea = self.kin.x_ea, -h_over_b * b
        moment = np.sum(fx * (ym - y_ea) - fy * (xm - x_ea))
        # flap mode at the rest face mid-points, rotated with the pitch
        x0m = 0.5 * (self.xw0 + np.roll(self.xw0, -1))
        y0m = 0.5 * (self.yw0 + np.roll(self.yw0, -1))
        mode = self.kin.modes(x0m, y0m)[2]
        ca, sa = np.cos(alpha), np.sin(alpha)
        mx, my = ca * mode[0] + sa * mode[1], -sa * mode[0] + ca * mode[1]
        flap_work = np.sum(fx * mx + fy * my)
        return np.array([fy.sum() / (q * 2 * b), moment / (q * (2 * b) ** 2), flap_work / (q * (2 * b) ** 2)])

    def loads(self, xi):
        """[C_l, C_m about the elastic axis, C_beta] of the current state at displacement xi."""
        return self.coefficients(self.wall_forces(xi), xi)

    # ---- time step ----------------------------------------------------------------------
    def step(self, xi, rate):
        """Advance one physical step to displacement xi (3,) with rate d xi / ds (3,).

        Returns
        -------
        ndarray (3,)
            Load coefficients minus those of the rest state.
        """
        flow, st = self.flow, self.settings
        self._set_motion(np.asarray(xi, float), np.asarray(rate, float))
        if self.step_index > 0:
            flow.w = np.ascontiguousarray(2.0 * self.w_n - self.w_nm1)
        first = None
        for inner in range(st.max_inner):
            rms = flow.iterate(self.w_n, self.w_nm1, self.vol_n, self.vol_nm1, self.dt)
            if not np.isfinite(rms):
                raise InputError(f"Euler solver diverged (non-finite residual) at Mach {flow.mach:g}, "
                                 f"grid {flow.grid.name}, physical step {self.step_index}")
            first = rms if first is None else first
            if inner + 1 >= st.min_inner and rms <= st.inner_drop * first:
                break
        self.inner_counts.append(inner + 1)
        self.w_nm1, self.w_n = self.w_n, flow.w.copy()
        self.vol_nm1, self.vol_n = self.vol_n, flow.vol.copy()
        if self.mode == "ale":
            self.x_prev, self.y_prev, self.swept_prev = self._pending
        self.step_index += 1
        self.forces = self.wall_forces(xi)
        return self.coefficients(self.forces, xi) - self.base_loads

    # ---- snapshots (in memory) and checkpoints (on disk) ----------------------------------
    # what `step` changes: the time levels and their volumes, the moved grid (ALE), the counts
    _STEPPED = ("w_n", "w_nm1", "vol_n", "vol_nm1", "swept_prev", "x_prev", "y_prev", "step_index")

    def snapshot(self):
        """Copies of everything `step` changes (the above, the inner-iteration counts and the
        flow's arrays, its moved geometry included), for `restore` in this process; any mode
        (`save_checkpoint` writes one to disk)."""
        saved = {name: copy.deepcopy(getattr(self, name)) for name in self._STEPPED}
        saved["inner_counts"] = list(self.inner_counts)
        saved["flow"] = {name: copy.deepcopy(value) for name, value in vars(self.flow).items()
                         if isinstance(value, (np.ndarray, tuple))}
        return saved

    def restore(self, saved):
        """Return to a `snapshot` of this run (it stays usable: the copies are copied again)."""
        for name, value in saved.items():
            if name == "flow":
                for key, array in value.items():
                    setattr(self.flow, key, copy.deepcopy(array))
            elif name == "inner_counts":
                self.inner_counts[:] = value
            else:
                setattr(self, name, copy.deepcopy(value))

    def save_checkpoint(self, path, key, **extra):
        """Write a `snapshot` (any mode) to the .npz file `path`, whole or not at all, under `key`
        (a string naming what the run is: `load_checkpoint` refuses another), with `extra` arrays
        (e.g. the loads so far) beside it: a long run can stop and go on in another process."""
        from flutter_sim.cache_files import savez_atomically

        arrays = {"checkpoint_key": np.array(key)}
        for name, value in self.snapshot().items():
            items = value.items() if name == "flow" else [("", value)]
            for inner, item in items:
                stem = f"{name}/{inner}" if inner else name
                if isinstance(item, tuple):
                    arrays.update({f"{stem}/tuple{i}": np.asarray(part) for i, part in enumerate(item)})
                elif item is not None:
                    arrays[stem] = np.asarray(item)
        savez_atomically(path, **arrays, **{f"extra/{name}": np.asarray(v) for name, v in extra.items()})

    def load_checkpoint(self, path, key):
        """Restore a `save_checkpoint` of a run of the same grid and settings (`key` equal);
        returns its extra arrays, or None if `path` does not exist or holds another run (the
        run is then left as it was)."""
        if not os.path.exists(path):
            return None
        try:
            with np.load(path) as data:
                if str(data["checkpoint_key"]) != key:
                    return None
                arrays = {name: data[name] for name in data.files}
        except UNREADABLE_NPZ_ERRORS:
            return None
        saved = {"flow": {}}
        for stem, array in arrays.items():
            parts = stem.split("/")
            if parts[0] in ("checkpoint_key", "extra"):
                continue
            target, name = (saved["flow"], parts[1]) if parts[0] == "flow" else (saved, parts[0])
            if parts[-1].startswith("tuple"):
                target.setdefault(name, {})[int(parts[-1][5:])] = array
            else:
                target[name] = array
        for target in (saved, saved["flow"]):
            for name, value in target.items():
                if isinstance(value, dict) and name != "flow":
                    target[name] = tuple(value[i] for i in range(len(value)))
        saved.setdefault("swept_prev", None)
        saved["step_index"] = int(saved["step_index"])
        saved["inner_counts"] = [int(n) for n in saved["inner_counts"]]
        self.restore(saved)
        return {stem[len("extra/"):]: array for stem, array in arrays.items() if stem.startswith("extra/")}
