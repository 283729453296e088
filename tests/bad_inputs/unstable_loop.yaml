# run: sine100 fb
# expect: unstable | allow_unstable
servo:
  ros__parameters:
    gain_scale: 8.0
