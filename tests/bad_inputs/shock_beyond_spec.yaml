# run: shock fb
# expect: profile.peak_g | accept_shock_g
shaker:
  ros__parameters:
    profile:
      peak_g: 20.0
