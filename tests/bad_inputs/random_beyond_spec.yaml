# run: random fb
# expect: profile.rms_g | accept_level_g
shaker:
  ros__parameters:
    profile:
      rms_g: 1.5
