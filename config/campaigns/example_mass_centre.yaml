# Example: the same tests on a drive whose arm mass centre is moved away from the pivot.
# A campaign is defaults (inherited by every run) plus run entries: profiles x controller sets,
# with optional per-entry drive, params and a tag that keeps run ids apart.  Parameter names
# are the node schemas' (docs/parameters.md, or config/params/<node>.yaml).
campaign: example_mass_centre
description: >
  Feedback only, the fixed IIR feedforward and the disturbance observer on the 1 G sines and
  random, on the default drive (arm mass centre 0.096 mm from the pivot) and with the mass
  centre moved to 3 mm.  l_gy enters G_r (eq. 2.13): the pivot-bending term's zeros and the
  rigid-body gain change (crossover 608 -> 596 Hz).  The bench designs the IIR fit and the
  observer's nominal plant from each run's own drive, so both follow the change.
defaults:
  drive: rigid_once
  bench: {seed: 1}
runs:
  - profiles: [sine40, sine100, sine200, random]
    controllers: [fb, iir, dob]
  - profiles: [sine40, sine100, sine200, random]
    controllers: [fb, iir, dob]
    tag: moved
    params:
      drive_plant:
        actuator.l_gy: 3.0e-3      # m, pivot to arm mass centre (default 0.096e-3)
