# run: random fb
# expect: hold_s | multiple
shaker:
  ros__parameters:
    profile:
      hold_s: 1.23e-4
