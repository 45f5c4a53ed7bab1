# Example sweep (README, "Sweeps"): 4 flaps x 4 CG offsets x 2 plunge frequencies x 2 LQG state
# weights = 64 cases at Mach 0, each: open-loop analysis, fixed LQG design at 1.05 v*_f and its
# closed-loop flutter speed, a noise-free 1 s pitch-rate perturbation run at 1.1 v*_f, and the
# same run disturbed by 1e-3 rad sensor noise (seed 0) and the default light Dryden turbulence.
# (No process noise: process_noise 1e-6 is a strong load, and the rate-aware LQG is refused
# for it on the default actuator; README "Sweeps on Dask".)
# Run: scripts/flutter sweep config/sweep_example.yaml   (local Dask cluster, one worker per CPU)
description: LQG flutter-speed increase over CG offset, plunge frequency and state weight, per flap
output: sweeps/example
base:
  preset: karpel1981
  aero: vortex
  mach: 0.0
  controller: lqg
  design_speed_ratio: 1.05
  perturbation_speed_ratio: 1.1
  duration_s: 1.0
  measurement_noise: 1.0e-3
  seed: 0
grid:
  flap: [plain, morph2, morph3, morph4]
  section.x_alpha: [0.15, 0.2, 0.25, 0.3]
  section.omega_h_over_alpha: [0.4, 0.5]
  controller_options.q: [1.0, 10.0]
