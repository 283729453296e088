# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
accel_pair:
  ros__parameters:
    # sample period of the accelerometer channel; allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # seed of the sensor-noise generator; the bench sets it per run; allowed: an integer >= 0
    seed: 2
    # signed distance of sensor A from the actuator axis (assumed); allowed: a number >= -0.2 and <= 0.2 [m]
    radius_a_m: 0.045
    # signed distance of sensor B from the actuator axis (assumed); allowed: a number >= -0.2 and <= 0.2 [m]
    radius_b_m: -0.045
    # relative gain error of sensor A (bench tests: 1.6-7.9 %, mean 4.25 %); allowed: a number >= -0.5 and <= 0.5
    gain_error_a: 0.0425
    # relative gain error of sensor B; allowed: a number >= -0.5 and <= 0.5
    gain_error_b: 0.0425
    # white noise of each sensor (200 ug/sqrt(Hz), a low-cost sensor of the period; assumed); allowed: a number >= 0 [m/s^2/sqrt(Hz)]
    noise_density: 0.00196
    # sensor output per acceleration (0.5 V/g; assumed); allowed: a number > 0 [V/(m/s^2)]
    sensitivity_v_per_mps2: 0.051
    lpf:
      # anti-alias low-pass before the feedforward (-3 dB at 1 kHz); allowed: a number > 0 [Hz]
      freq_hz: 1000.0
      # low-pass damping (Butterworth); allowed: a number > 0
      zeta: 0.7071
      # low-pass order; allowed: an integer >= 1 and <= 2
      order: 2
    adc:
      # accelerometer ADC bit depth (KAD2 = 4096/5 count/V); allowed: an integer >= 4 and <= 24
      bits: 12
      # accelerometer ADC full span (+-2.5 V); allowed: a number > 0 [V]
      span_v: 5.0
      # quantize the accelerometer ADC; allowed: true or false
      quantize: true
