# Drive configuration "literal": the dissertation's sum as printed, G_Fh = G_h + G_r + G_s.
# Both G_h and G_r contain the rigid-body inertia, which the paper's 635 Hz crossover needs
# with the listed gains; it also puts an antiresonance near 34 Hz into G_Fh (a lightly damped
# pole pair of G_ref). The servo runs at the printed gain.
drive_plant:
  ros__parameters:
    actuator:
      reading: literal
servo:
  ros__parameters:
    gain_scale: 1.0
