# Example `flutter launch --config` file (the ros__parameters layout of `--ros-args --params-file`):
#   scripts/flutter launch --config config/launch_lqg.yaml
#   scripts/flutter launch --config config/launch_lqg.yaml --controller-option q=1   (an option over the file's)
# Keys under /** go to every node: the scenario fields (flutter_sim.scenario.Scenario).
/**:
  ros__parameters:
    flap: morph2
    speed_ratio: 1.1
    duration_s: 1.0
    seed: 3
# The controller node: the controller's name and its keyword options as one JSON object
# (for lqg: the design's options, flutter_controller.designs; design_speed_ratio fixes the
# design speed at that multiple of the open-loop flutter speed instead of the run's own speed).
flutter_controller:
  ros__parameters:
    controller: lqg
    controller_options_json: '{"q": 10.0, "r": 1.0, "state_weight": "paper", "design_speed_ratio": 1.05}'
