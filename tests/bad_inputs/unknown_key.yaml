# run: sine100 fb
# expect: gain_scal | gain_scale
servo:
  ros__parameters:
    gain_scal: 2.0
