"""Unsteady aerodynamics of the wing section.

``theodorsen``: exact incompressible reference loads (C(k), NACA 496 flap terms).
``source``: the ``Motion`` input and the ``TrainingSource`` protocol a ROM is trained on.
``vortex``: the unsteady discrete-vortex solver, one ``TrainingSource`` implementation.
"""
