# run: sine100 fb
# expect: servox | unknown node
servox:
  ros__parameters:
    gain_scale: 2.0
