# The scoring suite, version 1: what `hdd-bench score` runs to give a controller set its scorecard
# (docs/scoring.md). Every scorecard prints this suite's name, version and content hash (SHA-256 of
# the parsed content: comments and layout do not change it); `hdd-bench leaderboard` merges only
# scorecards of one suite. Change anything below and it is another suite: give it another version.
#
#   .venv/bin/hdd-bench score fb dob servo+peak_filter --out bags/score
#
# Each profile is a named profile of the bench (docs/experiments.md) with the suite's own bench
# values (duration, settling time, seed) and overrides of the shaker and the plant; `measure` is the
# PES figure its ratio to feedback only is taken on, `weight` its weight in the headline score.
# Every drive runs every profile: the nominal drive and the drawn ones.
suite: hdd-servo-score
version: 1
description: >
  White's disturbance-rejection tests on the 5.25-inch drive, track following: the paper's sines at
  40, 60, 100 and 200 Hz, stepped sines over 10 Hz-1 kHz, the held uniform random of Chapter 4
  (0.53 G RMS) and Chapter 6 (0.48 G RMS), the 2 G 10 ms half-sine shock, the spindle's repeatable
  runout, and a quiet run with PES noise for the noise floor; on the nominal drive and on 24 drives
  drawn from the shipped population's distributions.
drive: rigid_once                # the drive reading: the actuator's rigid body counted once (docs/model.md)
bench: {seed: 1, settle_s: 0.2}
profiles:
  sine40:     {profile: sine40, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}
  sine60:     {profile: sine60, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}
  sine100:    {profile: sine100, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}
  sine200:    {profile: sine200, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}
  stepped:    {profile: stepped, measure: response, weight: 1.0}          # 24 frequencies, its own 5.26 s
  random_ch4: {profile: random, bench: {duration_s: 1.0}, measure: rms_per_g, weight: 1.0}
  random_ch6:
    profile: random
    bench: {duration_s: 1.0, seed: 6}    # seed: another draw of the random than Chapter 4's
    shaker: {profile.rms_g: 0.48}        # the level of the feedback-only run of Chapter 6.1
    measure: rms_per_g
    weight: 1.0
  shock:      {profile: shock, bench: {duration_s: 0.3, settle_s: 0.0}, measure: peak, weight: 1.0}   # analysed from t = 0
  runout:     {profile: runout, bench: {duration_s: 1.0}, measure: rro, weight: 1.0}
  quiet:
    profile: quiet
    bench: {duration_s: 0.5}
    params: {drive_plant: {pes.noise_rms_m: 0.05e-6}}    # the noise floor: PES noise on, no disturbance
    measure: three_sigma
    weight: 1.0
training: {profile: train, duration_s: 20.0}     # a frozen FxLMS trains this long on each drive first (the paper's 20 s)
population:                      # the distributions of config/campaigns/population.yaml, copied so the hash covers them
  drives: 24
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
off_track: {track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}
margins_profile: runout          # the stability margins are those of the loop as designed for this profile
headline: {min_yield: 0.95}      # a set stable and accepted on fewer of the drawn drives is not ranked by its score
# the cost section (outside the score): the direct loop timed on 5 s of this profile, the fastest of
# 3 runs; a 0.02 s run in the graph modes
cost: {profile: random_ch4, duration_s: 5.0, repeats: 3, graph_check: {profile: sine100, duration_s: 0.02}}
