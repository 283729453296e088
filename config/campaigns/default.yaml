# The main job's campaign: track following on both readings of the actuator model (MODEL.md
# section 1) with every controller set of the dissertation, so the report shows them side by
# side against the paper.  Run ids: <profile>_<controller set>[@tag] (EXPERIMENTS.md).
# Frozen FxLMS runs (fxlms, fxlmsdob) load the final weights of train_fxlmsad with the same
# tag; the bench runs the training first.
campaign: default
description: >
  Track following at the paper's levels (1 G sines at 40/60/100/200 Hz, 0.53 G RMS uniform
  random held 1 ms, 2 G 10 ms half-sine shock, stepped sines 10 Hz - 1 kHz) on the default
  drive configuration (rigid_once) and on the literal reading: feedback only, the fixed IIR
  feedforward, the FxLMS feedforward trained on random and frozen, the disturbance observer
  (Q at 5 kHz) and the FxLMS + observer combination.
defaults:
  drive: rigid_once
  bench:
    seed: 1
runs:
  - profiles: [sine40, sine60, sine100, sine200, random, shock, stepped]
    controllers: [fb]
  - profiles: [sine40, sine60, sine100, sine200, random, shock]
    controllers: [iir, dob, fxlms, fxlmsdob]
  - profiles: [train]
    controllers: [fxlmsad]
  - profiles: [sine40, sine60, sine100, sine200, random, shock, stepped]
    controllers: [fb]
    drive: literal
    tag: literal
  - profiles: [sine40, sine60, sine100, sine200, random, shock]
    controllers: [iir, dob, fxlms, fxlmsdob]
    drive: literal
    tag: literal
  - profiles: [train]
    controllers: [fxlmsad]
    drive: literal
    tag: literal
