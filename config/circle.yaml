# The paper's Simulation 1: a circle of radius 8 m at 0.15 rad/s, two hanging obstacles.
# Under each obstacle the load must be turned by pi/2, so dexterous mode (sigma = 1) is requested
# and theta_d = omega t + pi/2; elsewhere energy-saving mode (sigma = 0).
# Not given in the paper (notes, point 7), chosen here:
#   - obstacles at t = 10-16 s and 30-36 s (a quarter turn apart on the circle);
#   - start 1.8 m off the path, at rest (a robot with mass starts still), heading where the
#     path goes, so the transient shows and stays within what the floor gives;
#   - the robot's geometry: r = 0.05 m, lx + ly = 0.35 m (as in the notes), on the dynamic
#     plant's default robot (docs/plant.md);
#   - energy-saving mode is activated once its yaw rate stays under 1 rad/s: a faster turn,
#     asked of a robot at speed, asks the rollers for more grip than the floor has.
duration: 60.0
settle_time: 20.0
robot:
  wheel_radius: 0.05
  half_length: 0.20
  half_width: 0.15
  max_wheel_speed: 50.0
initial_state: {x: 1.0, y: -6.5, theta: 0.0, v1: 0.0, v2: 0.0}
trajectory:
  position: {type: circle, center: [0.0, 0.0], radius: 8.0, omega: 0.15}
  orientation: {type: linear, offset: 1.5707963267948966, rate: 0.15}
gains: {position_p: [1.0, 1.0], position_d: [1.0, 1.0], orientation: 0.75, transversal: 0.65}
sigma:
  initial: 0
  switches: [[10.0, 1], [16.0, 0], [30.0, 1], [36.0, 0]]
noise: {model: sampled, q: 0.4, k: 0.1, step: 0.001, seed: 1}
supervisor: {max_yaw_rate: 1.0}
plant: {model: dynamic}
# drive_lag, dead_time, ramp_rate: what `mecanum-hil identify config/circle.yaml` measures.
controller: {rate_hz: 100, drive_lag: 0.0119, dead_time: 0.0, ramp_rate: 60.5}
drive: {powers_period: 0.05}  # Get_Powers at 20 Hz: the measured energy in summary.json
