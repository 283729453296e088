# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
fxlms_ff:
  ros__parameters:
    # FIR update period; the paper found 100 us best; must be a multiple of the base period; allowed: a number >= 1e-06 and <= 0.01 [s]
    sample_time_s: 0.0001
    # FIR length L + 1 (the paper: about 40); allowed: an integer >= 1 and <= 1000
    taps: 40
    # step size as a fraction of the mean-convergence bound 1/((L+1) mean(h_hat^2)); allowed: a number > 0 and <= 1
    step_fraction: 0.1
    # explicit step size in SI units of eq. 3.10 (0 = use step_fraction); the paper's 1.5e-7 is in unstated units; allowed: a number >= 0 [V^2/(m^2 (rad/s^2)^2)]
    mu: 0.0
