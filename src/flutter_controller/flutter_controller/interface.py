"""The controller interface: what the offline simulation and the ROS controller node execute.

Per DESIGN.md "One step of the loop": at plant step k the controller receives the measurement
y_k = [h/b, alpha (rad), beta (rad)] and answers the flap command beta_c (rad) that the plant
holds over [k, k+1]. A controller class is constructed as ``cls(context, **options)`` with a
`ControllerContext`, so it can design itself for the scenario's model and speed.
"""
from abc import ABC, abstractmethod
from dataclasses import dataclass
import functools

from flutter_sim import scenario as scenario_module


@dataclass(frozen=True)
class ControllerContext:
    """What a controller may know about the loop it runs in.

    Attributes
    ----------
    scenario : flutter_sim.scenario.Scenario
    model : AeroelasticModel
        The coupled model (``state_matrices(v_star)``, ``measurement_matrix(outputs)``), tau time.
    v_star : float
        The plant's reduced velocity.
    """

    scenario: object
    model: object
    v_star: float

    @classmethod
    def from_scenario(cls, scenario):
        """Context of a scenario: its model and plant speed (both cached per configuration)."""
        return cls(scenario, scenario_module.scenario_model(scenario),
                   scenario_module.plant_speed(scenario))

    @property
    def omega_alpha(self):
        """Pitch frequency [rad/s]: tau = omega_alpha t."""
        return float(self.model.params.omega_alpha)

    @property
    def dt_tau(self):
        """Sample step in tau (omega_alpha * dt_s)."""
        return self.omega_alpha * self.scenario.dt_s

    @functools.cached_property
    def open_loop_flutter_speed(self):
        """Open-loop flutter v* of the scenario's section, flap and Mach."""
        return scenario_module.open_loop_flutter(self.scenario).flutter_speed


class Controller(ABC):
    """A discrete-time flap controller running at the plant's sample rate.

    Subclasses set ``name`` and implement `reset` and `on_measurement`; they are constructed as
    ``Subclass(context, **options)`` with a `ControllerContext`.
    """

    name = "controller"

    @abstractmethod
    def reset(self):
        """Return to the initial state (called before step 0)."""

    @abstractmethod
    def on_measurement(self, step, y):
        """Answer measurement y_k.

        Parameters
        ----------
        step : int
            Plant step k (0 at the scenario start).
        y : (3,) ndarray
            [h/b, alpha (rad), beta (rad)], measurement noise included.

        Returns
        -------
        float
            Flap command beta_c [rad], held by the plant over [k, k+1].
        """
