# Example: a parameter sweep.  A run entry's `sweep:` maps <node>.<parameter> (any key of the
# run's nodes: bench, shaker, drive_plant, accel_pair, or a controller every set of the entry
# has) to a list of values; each point is one run, whose run id names its values
# (sine100_dob~q_cutoff_hz=1500).  `sweep_mode: zip` pairs several lists element-wise instead
# of running every combination.  The report draws each metric against the swept value.
#
#   .venv/bin/hdd-bench campaign config/campaigns/example_sweep.yaml --out bags/example_sweep
campaign: example_sweep
description: >
  The disturbance observer's Q-filter cut-off at 1.5, 3 and 5 kHz on the 1 G 100 Hz sine, each
  point against the one feedback-only run: the lower the cut-off, the more of the disturbance
  the observer leaves at 100 Hz (|1 - Q| is larger there), for the margin that makes 1.5 kHz
  the cut-off that holds on every drive of the shipped population (the set dobrobust).
defaults:
  drive: rigid_once
  bench: {seed: 1, duration_s: 0.3, settle_s: 0.1}
runs:
  - profiles: [sine100]
    controllers: [fb]
  - profiles: [sine100]
    controllers: [dob]
    sweep:
      disturbance_observer.q_cutoff_hz: [1500, 3000, 5000]     # Hz
