# campaign
# expect: runs[0]: sweep | disturbance_observer.q_cutof_hz | did you mean q_cutoff_hz | its parameters
# A sweep over a misspelt key of the observer: refused before any run, with the node's keys.
campaign: bad_sweep_key
runs:
  - profiles: [sine100]
    controllers: [dob]
    sweep:
      disturbance_observer.q_cutof_hz: [1500, 3000]
