# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
iir_ff:
  ros__parameters:
    # feedforward sample period; allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # numerator in z^-1; empty = the bench fits G_ref of the run's drive (hdd-bench iir-design shows the fit); allowed: a list of numbers [V/(rad/s^2)]
    b: []
    # denominator in z^-1 (a[0] = 1), any order; every pole at |z| < 0.999; empty = designed with b; allowed: a list of numbers
    a: []
    # low end of the band the fit covers (the sensors are usable from 20 Hz); allowed: a number > 0 [Hz]
    fit_low_hz: 20.0
    # high end of the fit band (the sensors' 1 kHz low-pass); allowed: a number > 0 [Hz]
    fit_high_hz: 1000.0
