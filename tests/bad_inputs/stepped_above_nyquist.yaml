# run: stepped fb
# expect: f_stop_hz | Nyquist
shaker:
  ros__parameters:
    profile:
      f_stop_hz: 20000.0
