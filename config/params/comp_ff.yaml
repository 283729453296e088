# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
comp_ff:
  ros__parameters:
    # sample period (set by the bench to Ts); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # numerator in z^-1; empty = designed from the run's drive and sensors; allowed: a list of numbers [V/(rad/s^2)]
    b: []
    # denominator in z^-1 (a[0] = 1); empty = designed with b; allowed: a list of numbers
    a: []
    # low end of the fitted band (the sensors are usable from 20 Hz); allowed: a number > 0 [Hz]
    fit_low_hz: 20.0
    # high end of the fitted band (the sensors' 1 kHz low-pass); allowed: a number > 0 [Hz]
    fit_high_hz: 1000.0
    # order of the fitted IIR; allowed: an integer >= 1 and <= 12
    order: 6
