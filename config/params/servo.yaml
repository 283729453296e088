# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
servo:
  ros__parameters:
    # servo sample period Ts; allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    lead_lag:
      # zeros of G_c, eq. (2.19); allowed: a list of numbers > 0 [Hz]
      zeros_hz: [64.0, 67.0]
      # poles of G_c, eq. (2.19); allowed: a list of numbers > 0 [Hz]
      poles_hz: [6.1, 3280.0]
    # software gain K_1 (Table A.2); allowed: a number > 0
    k_1: 4.0
    # LOOPGAIN; its sign makes the feedback negative; allowed: a number >= -100 and < 0
    loopgain: -3.1060218
    # K_pes the servo assumes when turning the PES reading into ADC volts; allowed: a number > 0 [V/m]
    pes_gain_v_per_m: 110000.0
    # multiplies the whole servo gain; 2 keeps the crossover for the rigid_once reading, 1 for literal; allowed: a number > 0 and <= 100
    gain_scale: 2.0
