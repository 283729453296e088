# run: sine100 fb
# expect: lpf.order | <= 2
accel_pair:
  ros__parameters:
    lpf:
      order: 3
