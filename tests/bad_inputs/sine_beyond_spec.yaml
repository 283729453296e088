# run: sine100 fb
# expect: profile.amplitude_g | accept_level_g
shaker:
  ros__parameters:
    profile:
      amplitude_g: 3.0
