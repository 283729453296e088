# Drive configuration "joint_fit": the reading a joint search of the interpretation keys fits best
# (hdd-bench consistency --write-drive; docs/model.md, section 9), on the actuator reading
# rigid_once, every other parameter rigid_once's. Moved, each within the bounds the text allows:
#   arm-bending mode scale (m_s, b_s, k_s each x): 2280 (rigid_once: 1000)
#   VCM low-pass damping: 0.5 (rigid_once: 0.7071)
#   random profile's hold: 4.7 ms (rigid_once: 1 ms)
# Its residual over the 23 published simulation figures (each one's deviation over the
# report's tolerance for 'reproduces', RMS): 1.50 (rigid_once: 2.49); 13 of 23 figures within the tolerance.
# By group: open loop 0.92, feedback only 1.68, FxLMS 0.50, observer 1.78.
# Margins: feedback only 625 Hz, PM 25.0 deg, GM 3.80 dB, min |1+L| 0.291;
# with the observer (Q 5 kHz) PM 12.4 deg, GM 4.58 dB, min |1+L| 0.211, largest closed-loop pole |z| 0.9993.
drive_plant:
  ros__parameters:
    actuator:
      reading: rigid_once
      arm_mode_scale: 2280.0
    vcm_lpf:
      zeta: 0.5
servo:
  ros__parameters:
    gain_scale: 2.0
shaker:
  ros__parameters:
    profile:
      hold_s: 0.0047
