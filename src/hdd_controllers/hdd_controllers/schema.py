"""Declared parameters of the controller nodes."""
from hdd_common.params import Param, Schema

SERVO = Schema("servo", "lead-lag feedback servo G_c, bilinear at Ts (eqs. 2.19, 2.20)", (
    Param("sample_time_s", "float", 50e-6, "s", "servo sample period Ts", min=1e-6, max=1e-3),
    Param("lead_lag.zeros_hz", "float_list", [64.0, 67.0], "Hz", "zeros of G_c, eq. (2.19)", min=0, min_open=True),
    Param("lead_lag.poles_hz", "float_list", [6.1, 3280.0], "Hz", "poles of G_c, eq. (2.19)", min=0, min_open=True),
    Param("k_1", "float", 4.0, "1", "software gain K_1 (Table A.2)", min=0, min_open=True),
    Param("loopgain", "float", -3.1060218, "1", "LOOPGAIN; its sign makes the feedback negative",
          min=-100.0, max=0.0, max_open=True),
    Param("pes_gain_v_per_m", "float", 0.11e6, "V/m",
          "K_pes the servo assumes when turning the PES reading into ADC volts", min=0, min_open=True),
    Param("gain_scale", "float", 2.0, "1",
          "multiplies the whole servo gain; 2 keeps the crossover for the rigid_once reading, 1 for literal",
          min=0, min_open=True, max=100.0),
))

IIR_FF = Schema("iir_ff", "fixed IIR acceleration feedforward: by default a 3rd-order fit to G_ref (eq. 3.1), "
                "bilinear at Ts; given b and a, any order", (
    Param("sample_time_s", "float", 50e-6, "s", "feedforward sample period", min=1e-6, max=1e-3),
    Param("b", "float_list", [], "V/(rad/s^2)",
          "numerator in z^-1; empty = the bench fits G_ref of the run's drive (hdd-bench iir-design shows the fit)"),
    Param("a", "float_list", [], "1",
          "denominator in z^-1 (a[0] = 1), any order; every pole at |z| < 0.999; empty = designed with b"),
    Param("fit_low_hz", "float", 20.0, "Hz", "low end of the band the fit covers (the sensors are usable from 20 Hz)",
          min=0, min_open=True),
    Param("fit_high_hz", "float", 1000.0, "Hz", "high end of the fit band (the sensors' 1 kHz low-pass)",
          min=0, min_open=True),
))

FXLMS_FF = Schema("fxlms_ff", "adaptive FIR acceleration feedforward by filtered-x LMS (eqs. 3.7, 3.10)", (
    Param("sample_time_s", "float", 50e-6, "s", "base sample period of the topics (set by the bench)",
          min=1e-6, max=1e-3),
    Param("update_period_s", "float", 100e-6, "s",
          "FIR update period; the paper found 100 us best; a whole multiple of the base period",
          min=1e-6, max=10e-3),
    Param("taps", "int", 40, "1", "FIR length L + 1 (the paper: about 40)", min=1, max=1000),
    Param("mode", "str", "adapt", "", "adapt: update the weights (eq. 3.10); frozen: keep the loaded weights",
          choices=("adapt", "frozen")),
    Param("step_fraction", "float", 0.02, "1",
          "step size as a fraction of the mean-convergence bound 1/((L+1) mean(xf^2)); a tenth is the usual choice, "
          "but the bound ignores G_out's ~0.8 ms delay and 0.1 diverged on sine100 here (0.05 on sine200)",
          min=0, max=1.0, min_open=True),
    Param("mu", "float", 0.0, "V^2/(m^2 (rad/s^2)^2)",
          "step size of eq. 3.10 in SI units (0 = step_fraction of the bound; the bench records the value used); "
          "the paper's 1.5e-7 is in unstated units", min=0),
    Param("step_bound", "float", 0.0, "V^2/(m^2 (rad/s^2)^2)",
          "the bound the bench computed from a feedback-only pilot of the run's profile (recorded, not an input)",
          min=0),
    Param("weights", "float_list", [], "V/(rad/s^2)",
          "initial weights w_0..w_L (empty = zeros); the bench fills them from weights_from"),
    Param("weights_from", "str", "",
          "", "run id (in a campaign) or bag directory whose final weights this run starts from "
          "(the paper: train on random, then run frozen)"),
    Param("g_out_hat.model", "str", "active", "",
          "the a-priori estimate G_out_hat: active = the run's actual closed loop (servo, and the observer if "
          "active); servo = the servo-only loop (wrong when the observer is on)", choices=("active", "servo")),
    Param("g_out_hat.length_s", "float", 0.03, "s", "length of the G_out_hat impulse response kept",
          min=1e-3, max=1.0),
    Param("g_out_hat.impulse", "float_list", [], "m/V",
          "G_out_hat at the update period, an impulse response (empty = the bench computes it)"),
    Param("weight_limit", "float", 1.0, "V/(rad/s^2)",
          "any |w_i| above this counts as divergence and stops the run (G_ref is ~2e-3 here)",
          min=0, min_open=True),
    Param("snapshot_period_s", "float", 0.01, "s", "how often the weights are published and recorded",
          min=1e-4, max=10.0),
))

DISTURBANCE_OBSERVER = Schema("disturbance_observer", "PES-only disturbance observer with a ZPET-like inverse (eq. 5.15)", (
    Param("sample_time_s", "float", 50e-6, "s", "observer sample period (set by the bench to Ts)",
          min=1e-6, max=1e-3),
    Param("q_cutoff_hz", "float", 5000.0, "Hz",
          "2nd-order Butterworth Q filter cut-off (5 kHz in the paper's simulation, 400 Hz in its experiments)",
          min=0, min_open=True),
    Param("extra_delay_s", "float", 150e-6, "s", "extra delay of the nominal plant G_pn", min=0, max=1e-3),
    Param("delay_includes_hold", "bool", True, "",
          "true: the 150 us is the whole effective delay, the hold's Ts/2 inside it (rho = 3 at 50 us, the "
          "paper's); false: a pure delay with the hold on top (rho = 4)"),
    Param("cancel_radius", "float", 0.9, "1",
          "zeros of B with Re z < 0 are cancelled (put in B^+) only inside this radius; zeros with Re z >= 0 "
          "whenever inside the unit circle", min=0, max=1.0),
    Param("inverse.b", "float_list", [], "V/m",
          "numerator of z^-d G_pn^-1 in z^-1 (empty = the bench designs it from the drive; "
          "hdd-bench dob-design shows it)"),
    Param("inverse.a", "float_list", [], "1", "denominator of z^-d G_pn^-1 in z^-1 (a[0] = 1)"),
    Param("delay_samples", "int", 0, "1", "d = rho + sigma (0 = designed with the inverse)", min=0, max=50),
    Param("alignment_extra_samples", "int", 0, "1",
          "what-if, off at 0: align by this many samples more than the design's rho + sigma (d = rho + sigma + n; "
          "the inverse is delayed to match). A shorter alignment is not causal: the bench cannot offer one",
          min=0, max=20),
    Param("rho", "int", 0, "1", "designed: the nominal plant's delay in samples (recorded, not an input)", min=0),
    Param("sigma", "int", 0, "1", "designed: the number of uncancellable zeros (recorded, not an input)", min=0),
))
