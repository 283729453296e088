# run: sine100 fb
# expect: lpf.freq_hz | > 0
accel_pair:
  ros__parameters:
    lpf:
      freq_hz: 0.0
