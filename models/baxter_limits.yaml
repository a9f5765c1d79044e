# Acceleration limits of Baxter's arm joints [rad/s^2], the same for the left and the right arm.
#
# The Baxter URDF (example-robot-data) carries position, velocity and effort limits but no
# acceleration limits. These values are the ones the robust-viability thesis' own code uses
# (chapter 2, Sec. 2.4.2 tests): a_max = [12, 2, 30, 30, 30, 30, 30] rad/s^2 for
# s0, s1, e0, e1, w0, w1, w2. The thesis text does not print them.
source: "robust viability thesis, chapter 2 test code: a_max = [12, 2, 30, 30, 30, 30, 30] rad/s^2 per arm"
acceleration_limits:
  s0: 12.0
  s1: 2.0
  e0: 30.0
  e1: 30.0
  w0: 30.0
  w1: 30.0
  w2: 30.0
