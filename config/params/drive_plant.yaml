# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
drive_plant:
  ros__parameters:
    # base sample period Ts of the servo loop (20 kHz); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # seed of the PES-noise generator; the bench sets it per run; allowed: an integer >= 0
    seed: 1
    actuator:
      # rigid_once = G_r + G_s (rigid body once, bearing mode dropped; pair with servo.gain_scale 2); literal = printed G_h + G_r + G_s (rigid body twice, 34 Hz antiresonance); allowed: one of 'rigid_once', 'literal'
      reading: rigid_once
      # head moment arm; allowed: a number > 0 [m]
      l_h: 0.07
      # coil moment arm; allowed: a number > 0 [m]
      l_c: 0.036
      # pivot to arm mass centre; the parameter units vary most; allowed: a number >= -0.01 and <= 0.01 [m]
      l_gy: 9.6e-05
      # bearing-mode equivalent mass (J = m_h l_h^2 = 59.3e-6 kg m^2); allowed: a number > 0 [kg]
      m_h: 0.0121
      # bearing damping identified from the open loop (Sec. 2.3); allowed: a number >= 0 [N s/m]
      b_h: 1.205
      # bearing stiffness identified from the open loop (Sec. 2.3); allowed: a number > 0 [N/m]
      k_h: 1080.0
      # actuator mass; allowed: a number > 0 [kg]
      m_g: 0.1163
      # actuator inertia about its mass centre; allowed: a number > 0 [kg m^2]
      J_g: 5.9194e-05
      # fit coefficient of the pivot-bending damping term; allowed: a number >= 0
      beta_r: 7.0
      # pivot bending damping; allowed: a number >= 0 [N s/m]
      b_r: 36.0
      # pivot bending stiffness (2.1 kHz mode); allowed: a number > 0 [N/m]
      k_r: 20000000.0
      # arm bending mass as printed (scaled by arm_mode_scale); allowed: a number > 0 [kg]
      m_s: 2.5e-05
      # arm bending damping as printed (scaled by arm_mode_scale); allowed: a number >= 0 [N s/m]
      b_s: 0.007
      # arm bending stiffness as printed (scaled by arm_mode_scale); allowed: a number > 0 [N/m]
      k_s: 17000.0
      # multiplies m_s, b_s, k_s: 1000 gives the same 4.15 kHz, zeta 0.0054 mode at a stable gain; 1 = as printed (87 dB too much gain, unstable loop); allowed: a number > 0
      arm_mode_scale: 1000.0
    base:
      # drive inertia about the actuator axis; allowed: a number > 0 [kg m^2]
      J_d: 0.0106
      # shock-mount damping as printed (zeta ~ 30: overdamped); allowed: a number >= 0 [N m s/rad]
      b_sm: 500.0
      # shock-mount stiffness (sqrt(k_sm/J_d) = 127 Hz); allowed: a number > 0 [N m/rad]
      k_sm: 6720.0
      # apply the coil's reaction torque -l_c F_c to the base (the feedforward is not pure feedforward); allowed: true or false
      reaction_torque: true
    pes:
      # PES demodulator gain K_pes = 0.11 V/um; allowed: a number > 0 [V/m]
      k_pes: 110000.0
      # white PES noise before the ADC; off by default, 0.05 um when a run says 'PES noise on'; allowed: a number >= 0 [m]
      noise_rms_m: 0.0
    adc:
      # servo ADC bit depth (KAD = 1024/10 count/V); allowed: an integer >= 4 and <= 24
      bits: 10
      # servo ADC full span (+-5 V; ADGAIN = 10/1024 V/count); allowed: a number > 0 [V]
      span_v: 10.0
      # quantize the servo ADC (off: ideal converter, still clipped); allowed: true or false
      quantize: true
    dac:
      # servo DAC bit depth (KDA = 5/1024 V/count); allowed: an integer >= 4 and <= 24
      bits: 10
      # servo DAC full span (+-2.5 V; DAGAIN = 1024/5 count/V); allowed: a number > 0 [V]
      span_v: 5.0
      # quantize the servo DAC (off: ideal converter, still clipped); allowed: true or false
      quantize: true
    amp:
      # gain K_2 after the DAC; allowed: a number > 0
      k_2: 0.125
      # gain K_3 before the power amplifier; allowed: a number > 0
      k_3: 1.0
      # power amplifier transconductance K_a; allowed: a number > 0 [A/V]
      k_a: 2.0
      # VCM force constant K_F; allowed: a number > 0 [N/A]
      k_f: 2.8
    vcm_lpf:
      # VCM command low-pass natural frequency; allowed: a number > 0 [Hz]
      freq_hz: 2800.0
      # VCM low-pass damping (unstated in the paper; Butterworth); allowed: a number > 0
      zeta: 0.7071
      # VCM low-pass order (the paper: 2nd order); allowed: an integer >= 1 and <= 2
      order: 2
    notch:
      # analog notch centre frequencies, eq. (2.18); allowed: a list of numbers > 0 [Hz]
      freqs_hz: [2100.0, 4100.0, 20000.0]
      # damping of each notch's poles; allowed: a number > 0
      zeta: 0.4
    loop:
      # the paper's 'about 40 us' of conversion and computation delay; allowed: a number >= 0 and <= 0.0005 [s]
      delay_s: 4.0e-05
      # true: the 40 us is the whole effective delay, the DAC hold's Ts/2 inside it (DAC updates 15 us after the sample); false: the DAC updates 40 us after the sample and the hold adds Ts/2 on top; allowed: true or false
      delay_includes_hold: true
