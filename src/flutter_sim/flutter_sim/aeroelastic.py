"""Coupled aeroelastic model (paper Eq. 13) of the section and an aerodynamic ROM.

State x_ae = [x_s (6), x_a (n_a)], x_s = [h/b, alpha, beta, d/dtau of them], x_a the ROM
state; time tau = omega_alpha t. With xi = C_s x_s, q = v*^2 / pi, S = diag(-1, 2, 2)
(coefficients -> generalized forces of Eq. 7) and the ROM (A_a, B_a, C_a, D_a) in tau:

    x_s' = (A_s + q B_s S D_a C_s) x_s + q B_s S C_a x_a + B_s K e_beta beta_c
    x_a' = B_a C_s x_s + A_a x_a

The flap command beta_c acts through the hinge spring (hinge moment K_beta (beta - beta_c)).
"""
import numpy as np

from .aero.registry import DEFAULT_SOURCE
from .rom import get_rom
from .structure import hinge_input, structural_state_space

COEFFICIENT_TO_FORCE = np.diag([-1.0, 2.0, 2.0])
N_STRUCTURAL = 6
# Rows of x_s that the named measurements select.
MEASUREMENTS = {"plunge": 0, "pitch": 1, "flap": 2, "plunge_rate": 3, "pitch_rate": 4, "flap_rate": 5}


class AeroelasticModel:
    """Eq. 13 for one section and ROM.

    Parameters
    ----------
    params : SectionParameters
    rom : AeroROM
        Aerodynamic ROM in aerodynamic time s (any object with ``n_states`` and
        ``structural_time(v_star, mu)``).
    """

    def __init__(self, params, rom):
        self.params = params
        self.rom = rom
        self.a_s, self.b_s = structural_state_space(params)
        self.c_s = np.hstack([np.eye(3), np.zeros((3, 3))])
        self.n_aero = rom.n_states
        self.n_states = N_STRUCTURAL + self.n_aero

    def state_matrices(self, v_star):
        """(A_ae (n, n), B_ae (n, 1)) at speed v*, input beta_c [rad], time tau."""
        a_a, b_a, c_a, d_a = self.rom.structural_time(v_star, self.params.mu)
        q = v_star ** 2 / np.pi
        force = q * self.b_s @ COEFFICIENT_TO_FORCE
        a = np.zeros((self.n_states, self.n_states))
        a[:N_STRUCTURAL, :N_STRUCTURAL] = self.a_s + force @ d_a @ self.c_s
        a[:N_STRUCTURAL, N_STRUCTURAL:] = force @ c_a
        a[N_STRUCTURAL:, :N_STRUCTURAL] = b_a @ self.c_s
        a[N_STRUCTURAL:, N_STRUCTURAL:] = a_a
        b = np.zeros((self.n_states, 1))
        b[:N_STRUCTURAL, 0] = self.b_s @ hinge_input(self.params)
        return a, b

    def state_matrix(self, v_star):
        """A_ae at v* (the callable :func:`flutter.find_flutter` takes)."""
        return self.state_matrices(v_star)[0]

    def measurement_matrix(self, outputs=("plunge", "pitch", "flap")):
        """C (m, n) selecting the named structural states (``MEASUREMENTS`` keys)."""
        unknown = [o for o in outputs if o not in MEASUREMENTS]
        if unknown:
            raise ValueError(f"unknown measurement '{unknown[0]}' (known: {', '.join(MEASUREMENTS)})")
        c = np.zeros((len(outputs), self.n_states))
        for row, name in enumerate(outputs):
            c[row, MEASUREMENTS[name]] = 1.0
        return c

    def force_matrix(self, v_star):
        """C_f (3, n): [C_l, C_m, C_beta] = D_a xi + C_a x_a (the same at every v*)."""
        _, _, c_a, d_a = self.rom.structural_time(v_star, self.params.mu)
        return np.hstack([d_a @ self.c_s, c_a])


def build_model(params, flap_kind, mach=0.0, aero=DEFAULT_SOURCE, source_options=None):
    """:class:`AeroelasticModel` with the cached ROM of the geometry, flap kind, Mach number and
    aerodynamic training source ``aero`` (a `flutter_sim.aero.registry` name; ``source_options``:
    its ``for_section`` options, `rom.get_rom`)."""
    return AeroelasticModel(params, get_rom(params, flap_kind, mach, aero=aero, source_options=source_options))
