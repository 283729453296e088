# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
disturbance_observer:
  ros__parameters:
    # observer sample period; allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # 2nd-order Butterworth Q filter cut-off (5 kHz sim, 400 Hz experiment); allowed: a number > 0 [Hz]
    q_cutoff_hz: 5000.0
    # extra delay of the nominal plant G_pn; allowed: a number >= 0 and <= 0.001 [s]
    extra_delay_s: 0.00015
    # plant delay in samples: 3 if the 150 us includes the hold, 4 if not; allowed: an integer >= 1 and <= 20
    rho: 3
