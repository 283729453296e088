# run: sine100 fb
# expect: line
servo:
  ros__parameters:
    gain_scale: [2.0
