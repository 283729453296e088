# campaign
# expect: runs[0]: sweep | zip | disturbance_observer.q_cutoff_hz: 3 | shaker.profile.amplitude_g: 2 | same length
# sweep_mode zip pairs the lists element-wise: lists of different lengths are refused.
campaign: bad_sweep_zip
runs:
  - profiles: [sine100]
    controllers: [dob]
    sweep_mode: zip
    sweep:
      disturbance_observer.q_cutoff_hz: [1500, 3000, 5000]
      shaker.profile.amplitude_g: [0.5, 1.0]
