# A population of 100 drives: unit-to-unit variation around the nominal drive of the dissertation, the
# four controller families on the paper's random base excitation, and the mass-centre sweep the
# dissertation motivates the adaptive feedforward with.
#
#   .venv/bin/hdd-bench population config/campaigns/population.yaml --out bags/population [--workers N]
#
# The spreads are the bench's assumption (the dissertation gives no tolerances): the pivot-to-
# mass-centre offset l_gy, which the paper names as the parameter that varies most, within
# +-0.1 mm (sd 0.05 mm); the bearing and the flexible modes +-10-20 % (sd), the force constant
# and the PES gain 3 %, the accelerometers' gain errors +-2 %. The sweep moves l_gy by up to +-2 mm.
campaign: population
description: 100 drives, fb / iir / fxlms / dob / dobrobust on random base excitation; the l_gy sweep
defaults:
  drive: rigid_once
  bench: {duration_s: 1.0, settle_s: 0.2, seed: 1}
population:
  drives: 100
  seed: 2026
  vary:
    drive_plant.actuator.l_gy: {normal: [0.096e-3, 0.05e-3]}
    drive_plant.actuator.k_h: {relative: 0.10}
    drive_plant.actuator.b_h: {relative: 0.20}
    drive_plant.actuator.beta_r: {relative: 0.10}
    drive_plant.actuator.k_r: {relative: 0.10}
    drive_plant.actuator.k_s: {relative: 0.10}
    drive_plant.amp.k_f: {relative: 0.03}
    drive_plant.pes.k_pes: {relative: 0.03}
    accel_pair.gain_error_a: {uniform: [-0.02, 0.02]}
    accel_pair.gain_error_b: {uniform: [-0.02, 0.02]}
  profiles: [random]
  controllers: [fb, iir, fxlms, dob, dobrobust]
  fxlms: train
  off_track: {track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}
  sweep:
    key: drive_plant.actuator.l_gy
    offsets: [-2.0e-3, -1.0e-3, -0.5e-3, 0.0, 0.5e-3, 1.0e-3, 2.0e-3]
    controllers: [fb, iir, fxlms]
