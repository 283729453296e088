# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
disturbance_observer:
  ros__parameters:
    # observer sample period (set by the bench to Ts); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # 2nd-order Butterworth Q filter cut-off (5 kHz in the paper's simulation, 400 Hz in its experiments); allowed: a number > 0 [Hz]
    q_cutoff_hz: 5000.0
    # extra delay of the nominal plant G_pn; allowed: a number >= 0 and <= 0.001 [s]
    extra_delay_s: 0.00015
    # true: the 150 us is the whole effective delay, the hold's Ts/2 inside it (rho = 3 at 50 us, the paper's); false: a pure delay with the hold on top (rho = 4); allowed: true or false
    delay_includes_hold: true
    # zeros of B with Re z < 0 are cancelled (put in B^+) only inside this radius; zeros with Re z >= 0 whenever inside the unit circle; allowed: a number >= 0 and <= 1
    cancel_radius: 0.9
    inverse:
      # numerator of z^-d G_pn^-1 in z^-1 (empty = the bench designs it from the drive; hdd-bench dob-design shows it); allowed: a list of numbers [V/m]
      b: []
      # denominator of z^-d G_pn^-1 in z^-1 (a[0] = 1); allowed: a list of numbers
      a: []
    # d = rho + sigma (0 = designed with the inverse); allowed: an integer >= 0 and <= 50
    delay_samples: 0
    # what-if, off at 0: align by this many samples more than the design's rho + sigma (d = rho + sigma + n; the inverse is delayed to match). A shorter alignment is not causal: the bench cannot offer one; allowed: an integer >= 0 and <= 20
    alignment_extra_samples: 0
    # designed: the nominal plant's delay in samples (recorded, not an input); allowed: an integer >= 0
    rho: 0
    # designed: the number of uncancellable zeros (recorded, not an input); allowed: an integer >= 0
    sigma: 0
