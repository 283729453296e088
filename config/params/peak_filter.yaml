# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
peak_filter:
  ros__parameters:
    # sample period (set by the bench to Ts); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # centre frequency f0; with freq_from_profile the design hook sets it from the run's profile (a sine's profile.freq_hz, a runout's profile.spindle_hz); allowed: a number > 0 [Hz]
    freq_hz: 100.0
    # take f0 from the run's profile when it has one frequency; false: always freq_hz; allowed: true or false
    freq_from_profile: true
    # the feedback at f0 becomes the servo's times 10^(gain_db/20): the PES at f0 drops by about as much (0: the filter does nothing); allowed: a number >= 0 [dB]
    gain_db: 20.0
    # -3 dB width of the band-pass around f0; allowed: a number > 0 [Hz]
    width_hz: 5.0
    # F = BP (alpha + beta z^-1): filled by the design hook so that F(f0) = (10^(gain_db/20) - 1) C(f0); leave it unset; allowed: a number [V/m]
    alpha: 0.0
    # see alpha: the phase match at f0, filled by the design hook; allowed: a number [V/m]
    beta: 0.0
