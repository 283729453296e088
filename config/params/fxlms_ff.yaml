# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
fxlms_ff:
  ros__parameters:
    # base sample period of the topics (set by the bench); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # FIR update period; the paper found 100 us best; a whole multiple of the base period; allowed: a number >= 1e-06 and <= 0.01 [s]
    update_period_s: 0.0001
    # FIR length L + 1 (the paper: about 40); allowed: an integer >= 1 and <= 1000
    taps: 40
    # adapt: update the weights (eq. 3.10); frozen: keep the loaded weights; allowed: one of 'adapt', 'frozen'
    mode: adapt
    # step size as a fraction of the mean-convergence bound 1/((L+1) mean(xf^2)); a tenth is the usual choice, but the bound ignores G_out's ~0.8 ms delay and 0.1 diverged on sine100 here (0.05 on sine200); allowed: a number > 0 and <= 1
    step_fraction: 0.02
    # step size of eq. 3.10 in SI units (0 = step_fraction of the bound; the bench records the value used); the paper's 1.5e-7 is in unstated units; allowed: a number >= 0 [V^2/(m^2 (rad/s^2)^2)]
    mu: 0.0
    # the bound the bench computed from a feedback-only pilot of the run's profile (recorded, not an input); allowed: a number >= 0 [V^2/(m^2 (rad/s^2)^2)]
    step_bound: 0.0
    # initial weights w_0..w_L (empty = zeros); the bench fills them from weights_from; allowed: a list of numbers [V/(rad/s^2)]
    weights: []
    # run id (in a campaign) or bag directory whose final weights this run starts from (the paper: train on random, then run frozen); allowed: a string
    weights_from: ""
    g_out_hat:
      # the a-priori estimate G_out_hat: active = the run's actual closed loop (servo, and the observer if active); servo = the servo-only loop (wrong when the observer is on); allowed: one of 'active', 'servo'
      model: active
      # length of the G_out_hat impulse response kept; allowed: a number >= 0.001 and <= 1 [s]
      length_s: 0.03
      # G_out_hat at the update period, an impulse response (empty = the bench computes it); allowed: a list of numbers [m/V]
      impulse: []
    # any |w_i| above this counts as divergence and stops the run (G_ref is ~2e-3 here); allowed: a number > 0 [V/(rad/s^2)]
    weight_limit: 1.0
    # how often the weights are published and recorded; allowed: a number >= 0.0001 and <= 10 [s]
    snapshot_period_s: 0.01
