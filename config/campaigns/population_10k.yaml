# Ten thousand drives: the population of config/campaigns/population.yaml (the same spreads), with
# feedback only and the robust observer on the paper's random base excitation, 1 s each.  No run
# writes its bag: each computes its metrics as it runs (the same numbers, bit for bit, as the
# analysis of its bag) and leaves a record of a few kB; the bags of the failed runs and of the three
# worst and the best drive per set by PES 3-sigma are made afterwards by simulating those runs again.
#
#   .venv/bin/hdd-bench population config/campaigns/population_10k.yaml --out bags/population_10k --workers 2
#
# 20 000 runs of 1 s: docs/performance.md has the rate measured on a two-core machine.
campaign: population_10k
description: 10 000 drives, fb and dobrobust on random base excitation; metrics in the loop, the worst bags kept
defaults:
  drive: rigid_once
  bench: {duration_s: 1.0, settle_s: 0.2, seed: 1}
population:
  drives: 10000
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
  controllers: [fb, dobrobust]
  off_track: {track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}
  keep_bags: [failed, {worst: 3, best: 1, metric: pes_3sigma_um}]
