"""Declared parameters of the controller nodes."""
from hdd_plant.params import Param, Schema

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

IIR_FF = Schema("iir_ff", "fixed 3rd-order IIR acceleration feedforward fitted to G_ref (eq. 3.1), bilinear at Ts", (
    Param("sample_time_s", "float", 50e-6, "s", "feedforward sample period", min=1e-6, max=1e-3),
    Param("b", "float_list", [], "V/(rad/s^2)",
          "numerator in z^-1; empty = the bench fits G_ref of the run's drive (hdd-bench iir-design shows the fit)"),
    Param("a", "float_list", [], "1", "denominator in z^-1 (a[0] = 1); empty = designed with b"),
    Param("fit_low_hz", "float", 20.0, "Hz", "low end of the band the fit covers (the sensors are usable from 20 Hz)",
          min=0, min_open=True),
    Param("fit_high_hz", "float", 1000.0, "Hz", "high end of the fit band (the sensors' 1 kHz low-pass)",
          min=0, min_open=True),
))

FXLMS_FF = Schema("fxlms_ff", "adaptive FIR acceleration feedforward by filtered-x LMS (eq. 3.10)", (
    Param("sample_time_s", "float", 100e-6, "s",
          "FIR update period; the paper found 100 us best; must be a multiple of the base period",
          min=1e-6, max=10e-3),
    Param("taps", "int", 40, "1", "FIR length L + 1 (the paper: about 40)", min=1, max=1000),
    Param("step_fraction", "float", 0.1, "1",
          "step size as a fraction of the mean-convergence bound 1/((L+1) mean(h_hat^2))", min=0, max=1.0,
          min_open=True),
    Param("mu", "float", 0.0, "V^2/(m^2 (rad/s^2)^2)",
          "explicit step size in SI units of eq. 3.10 (0 = use step_fraction); the paper's 1.5e-7 is in unstated units",
          min=0),
))

DISTURBANCE_OBSERVER = Schema("disturbance_observer", "PES-only disturbance observer (eq. 5.15)", (
    Param("sample_time_s", "float", 50e-6, "s", "observer sample period", min=1e-6, max=1e-3),
    Param("q_cutoff_hz", "float", 5000.0, "Hz", "2nd-order Butterworth Q filter cut-off (5 kHz sim, 400 Hz experiment)",
          min=0, min_open=True),
    Param("extra_delay_s", "float", 150e-6, "s", "extra delay of the nominal plant G_pn", min=0, max=1e-3),
    Param("rho", "int", 3, "1", "plant delay in samples: 3 if the 150 us includes the hold, 4 if not",
          min=1, max=20),
))
