"""The interface between an unsteady aerodynamic model and the ROM that is trained on it.

A training source turns a sampled motion of the section, xi(s) = [h/b, alpha, beta] and its
rate d xi / ds on a uniform grid of aerodynamic time s = U t / b, into the load coefficients
[C_l, C_m, C_beta] at the same samples (conventions in DESIGN.md). The vortex solver is one
implementation; a compressible CFD source can be another.
"""
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from flutter_sim.errors import InputError


@dataclass(frozen=True)
class Motion:
    """Sampled motion of the section, starting from rest before the first sample.

    Parameters
    ----------
    ds : float
        Sample step in aerodynamic time s = U t / b [semichords of travel], > 0.
    displacement : ndarray, shape (n, 3)
        [h/b, alpha [rad], beta [rad]] at s = 0, ds, ..., (n-1) ds.
    rate : ndarray, shape (n, 3)
        d/ds of `displacement` at the same samples [1/semichord of travel].
    """

    ds: float
    displacement: np.ndarray
    rate: np.ndarray

    def __post_init__(self):
        if not (np.isfinite(self.ds) and self.ds > 0):
            raise InputError(f"motion sample step ds must be positive, got {self.ds}")
        for name in ("displacement", "rate"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 2 or value.shape[1] != 3 or value.shape[0] == 0:
                raise InputError(f"motion {name} must have shape (n, 3), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise InputError(f"motion {name} contains non-finite values")
            object.__setattr__(self, name, value)
        if self.displacement.shape != self.rate.shape:
            raise InputError(f"motion displacement {self.displacement.shape} and rate "
                             f"{self.rate.shape} differ in shape")

    @property
    def n_samples(self):
        """Number of samples n."""
        return self.displacement.shape[0]

    @property
    def s(self):
        """Sample times [semichords of travel], shape (n,)."""
        return self.ds * np.arange(self.n_samples)


@runtime_checkable
class TrainingSource(Protocol):
    """A model that maps a `Motion` to load coefficients.

    Attributes
    ----------
    ds : float
        The sample step in s the source requires; ``simulate`` rejects other steps.
    """

    ds: float

    def simulate(self, motion):
        """Loads [C_l, C_m (about the elastic axis), C_beta], shape (n, 3), at the samples of
        `motion` (from rest before the first sample)."""
        ...

    def settings(self):
        """Everything that determines the output (JSON-serializable dict); keys the ROM cache."""
        ...


def check_motion_step(source, motion, rtol=1e-9):
    """Raise InputError unless ``motion.ds`` is the step `source` requires."""
    if abs(motion.ds - source.ds) > rtol * source.ds:
        raise InputError(f"motion sample step ds = {motion.ds:g} does not match the "
                         f"aerodynamic source's step ds = {source.ds:g}")
