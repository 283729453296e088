# Drive configuration "rigid_once" (the default): the rigid-body inertia counted once.
# G_Fh = G_r + G_s: the pivot-bending term G_r carries the rigid body; the bearing mode G_h,
# whose inertia duplicates it, is dropped. Half the high-frequency plant gain of the printed
# sum, so the servo gain is doubled to keep the crossover (see docs/model.md, section 1). G_ref is then
# nearly a constant and a 20-40 tap FIR feedforward can follow it, as the paper reports.
drive_plant:
  ros__parameters:
    actuator:
      reading: rigid_once
servo:
  ros__parameters:
    gain_scale: 2.0
