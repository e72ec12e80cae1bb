# Simulation 1 on a slippery floor (mu = 0.3, wet tiles): the rollers' grip gives mu g / sqrt(2)
# = 2.1 m/s^2 along the wheels' axes. The drives' VEL_RAMP is set for this floor (30 rev/s^2:
# 1.9 m/s^2 at the rim), so the final stop does not slide, and the controller, told that ramp
# (controller.ramp_rate), changes its yaw rate within it: the rollers keep their grip but for a
# little slip. With `controller.ramp_rate: null` the law's yaw rate steps at each switch and asks
# for more than the grip gives: the wheels slip, the encoders, which measure wheels, not the
# body, overstate the motion, and the odometry drifts from the true pose (odometry_drift in
# trace.csv and summary.json): the position the controller holds is not where the robot is.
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
supervisor: {max_yaw_rate: 1.0}
plant: {model: dynamic, friction_coefficient: 0.3}
controller: {rate_hz: 100, drive_lag: 0.0113, dead_time: 0.0, ramp_rate: 30.1}
drive: {powers_period: 0.05, vel_ramp_rate: 30.0}
