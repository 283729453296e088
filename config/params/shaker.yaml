# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
shaker:
  ros__parameters:
    # sample period of the excitation; allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # seed of random profiles and multisine phases; the bench sets it per run; allowed: an integer >= 0
    seed: 3
    # radius at which a level in G is tangential acceleration (r = l_h, the head's moment arm); allowed: a number > 0 [m]
    g_radius_m: 0.07
    # high-pass keeping the table's velocity and stroke bounded (0 = off); allowed: a number >= 0 and <= 5 [Hz]
    washout_hz: 1.0
    profile:
      # signal shape; allowed: one of 'sine', 'multisine', 'stepped', 'sweep', 'random_uniform', 'random_band', 'shock', 'quiet_then_sine', 'runout'
      kind: sine
      # base = table acceleration; plant_input = volts added at the DAC output; track = metres added to the track's position (the runout profile); allowed: one of 'base', 'plant_input', 'track'
      target: base
      # 0-to-peak level of sine-type profiles; allowed: a number >= 0 [G]
      amplitude_g: 1.0
      # 0-to-peak level when the target is the plant input; allowed: a number >= 0 [V]
      amplitude_v: 0.05
      # frequency of sine and quiet_then_sine; allowed: a number > 0 [Hz]
      freq_hz: 100.0
      # frequencies of a multisine; allowed: a list of numbers > 0 [Hz]
      freqs_hz: [40.0, 100.0]
      # levels of a multisine, one per frequency; allowed: a list of numbers >= 0 [G]
      amplitudes_g: [0.5, 0.5]
      # first frequency of stepped and swept sines; allowed: a number > 0 [Hz]
      f_start_hz: 10.0
      # last frequency of stepped and swept sines; allowed: a number > 0 [Hz]
      f_stop_hz: 1000.0
      # number of stepped-sine frequencies on a log grid (>= 20 for a response); allowed: an integer >= 1 and <= 1000
      points: 24
      # minimum dwell per stepped-sine frequency; allowed: a number > 0 [s]
      dwell_s: 0.1
      # minimum whole cycles per stepped-sine dwell; allowed: an integer >= 1
      min_cycles: 8
      # duration of one logarithmic sweep; allowed: a number > 0 [s]
      sweep_s: 2.0
      # RMS level of random profiles (the paper: 0.53 G RMS); allowed: a number >= 0 [G]
      rms_g: 0.53
      # RMS level of random profiles on the plant input; allowed: a number >= 0 [V]
      rms_v: 0.02
      # update period of uniform random (unstated; 1 ms reproduces 1.28 um RMS); a multiple of Ts; allowed: a number > 0 [s]
      hold_s: 0.001
      # pass band of band-limited random; allowed: a list of numbers > 0 [Hz]
      band_hz: [20.0, 1000.0]
      # half-sine shock peak (operating spec 2 G, non-operating 20 G); allowed: a number >= 0 [G]
      peak_g: 2.0
      # half-sine shock duration; allowed: a number > 0 [s]
      pulse_s: 0.01
      # time of the shock's onset; allowed: a number >= 0 [s]
      start_s: 0.05
      # quiet period before the sine of quiet_then_sine; allowed: a number >= 0 [s]
      quiet_s: 0.2
      # spindle frequency of the runout profile: the 5.25-inch drive spins at 3600 rpm; allowed: a number > 0 [Hz]
      spindle_hz: 60.0
      # 0-to-peak repeatable runout at harmonics 1..N of the spindle frequency: 2 um at the fundamental (about 1/6 of the 12.7 um track pitch at 2000 tpi: the disk stack's eccentricity on its spindle), falling off over the harmonics (disk and clamp distortion); the feedback loop leaves about one PES ADC count (0.09 um) of each; allowed: a list of numbers >= 0 [m]
      runout_amplitudes_m: [2.0e-06, 5.0e-07, 2.0e-07]
      # phase of each runout harmonic at t = 0, one per entry of profile.runout_amplitudes_m; allowed: a list of numbers [deg]
      runout_phases_deg: [0.0, 0.0, 0.0]
      # highest vibration level run without complaint (0-to-peak; sqrt(2) x RMS for random): the drive's operating spec is 0.25 G, the paper tested at 1 G; raise it to run beyond on purpose; allowed: a number >= 0 [G]
      accept_level_g: 1.0
      # highest shock peak run without complaint (operating spec 2 G, non-operating 20 G); allowed: a number >= 0 [G]
      accept_shock_g: 2.0
