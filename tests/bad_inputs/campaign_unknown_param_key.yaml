# campaign
# expect: q_cutof_hz | q_cutoff_hz
campaign: bad
runs:
  - profiles: [sine100]
    controllers: [dob]
    params:
      disturbance_observer: {q_cutof_hz: 400.0}
