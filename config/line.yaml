# The paper's Simulation 2: the straight line p_d = (5 + t/4, 5 + t/4) carrying a load under one
# hanging obstacle, where the load is turned to theta_d = 3 pi/4 (across the direction of travel).
# Not given in the paper (notes, point 7), chosen here:
#   - the obstacle is passed at t = 24-34 s;
#   - the robot starts 2.9 m from the line's start, at rest, heading along the line;
#   - the desired speed is 0.354 m/s, so the supervisor's thresholds are set below it, and
#     energy-saving mode is activated once its yaw rate stays under 1 rad/s (docs/modes.md,
#     circle.yaml);
#   - the dynamic plant's default robot (docs/plant.md).
duration: 60.0
settle_time: 20.0
robot:
  wheel_radius: 0.05
  half_length: 0.20
  half_width: 0.15
  max_wheel_speed: 50.0
initial_state: {x: 2.5, y: 3.5, theta: 0.7853981633974483, v1: 0.0, v2: 0.0}
trajectory:
  position: {type: line, start: [5.0, 5.0], velocity: [0.25, 0.25]}
  orientation: {type: constant, value: 2.356194490192345}
gains: {position_p: [1.0, 1.0], position_d: [1.0, 1.0], orientation: 0.75, transversal: 0.65}
sigma:
  initial: 0
  switches: [[24.0, 1], [34.0, 0]]
noise: {model: sampled, q: 0.4, k: 0.1, step: 0.001, seed: 2}
supervisor: {min_sagittal_speed: 0.2, fallback_sagittal_speed: 0.08, max_yaw_rate: 1.0}
plant: {model: dynamic}
# drive_lag, dead_time, ramp_rate: what `mecanum-hil identify config/line.yaml` measures.
controller: {rate_hz: 100, drive_lag: 0.0119, dead_time: 0.0, ramp_rate: 60.5}
drive: {powers_period: 0.05}  # Get_Powers at 20 Hz: the measured energy in summary.json
