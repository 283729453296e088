# run: sine100 dob
# expect: q_cutoff_hz | Nyquist
disturbance_observer:
  ros__parameters:
    q_cutoff_hz: 15000.0
