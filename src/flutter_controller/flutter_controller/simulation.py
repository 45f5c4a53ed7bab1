"""Offline closed-loop time simulation, the same per-step sequence as the ROS graph.

DESIGN.md "One step of the loop": at step k the plant gives y_k = C x_k + z_k, the controller
answers u_k = f(y_k), the plant holds u_k (through its actuator limits) over [k, k+1] with
process noise w_k, giving x_{k+1}. The plant comes from `flutter_sim.scenario.build_plant`,
which applies the scenario's pitch-rate perturbation at its step.
"""
import csv
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from flutter_sim.errors import InputError
from flutter_sim.metrics import response_metrics
from flutter_sim.scenario import build_plant


@dataclass
class SimulationResult:
    """Time histories of one run, one row per plant step k = 0 .. n_steps - 1.

    Attributes
    ----------
    time_s : (n,) array
        k * dt_s [s].
    state : (n, n_states) array
        True aeroelastic state x_k (first six: [h/b, alpha, beta, their d/dtau]).
    measurement : (n, 3) array
        y_k = [h/b, alpha, beta] with noise.
    flap_command : (n,) array
        beta_c answered by the controller [rad].
    applied_command : (n,) array
        beta_c after the actuator limits [rad].
    forces : (n, 3) array
        [C_l, C_m, C_beta] of x_k.
    v_star : float
    controller : str
    perturbation_step : int or None
    """

    time_s: np.ndarray
    state: np.ndarray
    measurement: np.ndarray
    flap_command: np.ndarray
    applied_command: np.ndarray
    forces: np.ndarray
    v_star: float
    controller: str
    perturbation_step: object

    @property
    def plunge(self):
        """True h/b, (n,)."""
        return self.state[:, 0]

    @property
    def pitch(self):
        """True alpha [rad], (n,)."""
        return self.state[:, 1]

    @property
    def flap(self):
        """True beta [rad], (n,)."""
        return self.state[:, 2]

    def metrics(self):
        """`flutter_sim.metrics.ResponseMetrics` of the true response and the applied command."""
        return response_metrics(self.time_s, self.plunge, self.pitch, self.flap, self.applied_command)

    def write_csv(self, path):
        """Columns: time_s, plunge, pitch_rad, flap_rad, flap_command_rad, applied_command_rad,
        measured plunge/pitch/flap, cl, cm, c_beta."""
        header = ["time_s", "plunge", "pitch_rad", "flap_rad", "flap_command_rad",
                  "applied_command_rad", "measured_plunge", "measured_pitch_rad",
                  "measured_flap_rad", "cl", "cm", "c_beta"]
        columns = np.column_stack([self.time_s, self.state[:, :3], self.flap_command,
                                   self.applied_command, self.measurement, self.forces])
        try:
            with open(path, "w", newline="") as handle:
                writer = csv.writer(handle)
                writer.writerow(header)
                writer.writerows(columns.tolist())
        except OSError as exc:
            raise InputError(f"cannot write CSV {path}: {exc.strerror}") from None
        return path


def simulate(scenario, controller, plant=None, progress=False):
    """Run the scenario's plant with ``controller`` for ``scenario.n_steps`` steps.

    Parameters
    ----------
    scenario : flutter_sim.scenario.Scenario
    controller : flutter_controller.interface.Controller
    plant : flutter_sim.plant.DiscretePlant, optional
        Default ``build_plant(scenario)``; it is reset before the run.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SimulationResult
    """
    plant = build_plant(scenario) if plant is None else plant
    plant.reset()
    controller.reset()
    n = scenario.n_steps
    states = np.empty((n, plant.n_states))
    measurements = np.empty((n, 3))
    commands = np.empty(n)
    applied = np.empty(n)
    for k in tqdm(range(n), desc=f"simulate {controller.name}", unit="step", disable=None if progress else True,
                  leave=False):
        states[k] = plant.state
        y = plant.measure()
        measurements[k] = y
        commands[k] = controller.on_measurement(k, y)
        applied[k] = plant.step(commands[k])
    return SimulationResult(
        time_s=np.arange(n) * scenario.dt_s, state=states, measurement=measurements,
        flap_command=commands, applied_command=applied, forces=states @ plant.force_matrix.T,
        v_star=plant.v_star, controller=controller.name, perturbation_step=plant.perturbation_step)


def plot_responses(results, path, title="", labels=None):
    """Figure of h/b, alpha, beta and beta_c over time (paper Fig. 15/16), one line per result.

    Parameters
    ----------
    results : sequence of SimulationResult
    path : str
        PNG file.
    title : str
    labels : sequence of str, optional
        Legend entries (default: the controller names).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(7.5, 8.5), sharex=True)
    axis_labels = ("h / b", "alpha [deg]", "beta [deg]", "beta_c [deg]")
    labels = [r.controller for r in results] if labels is None else labels
    for result, label in zip(results, labels):
        series = (result.plunge, np.degrees(result.pitch), np.degrees(result.flap),
                  np.degrees(result.applied_command))
        for ax, values in zip(axes, series):
            ax.plot(result.time_s, values, lw=1.0, label=label)
    for ax, axis_label in zip(axes, axis_labels):
        ax.set_ylabel(axis_label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise InputError(f"cannot write figure {path}: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return path
