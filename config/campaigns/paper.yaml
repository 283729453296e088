# The paper campaign: every simulation test of the dissertation's Chapters 4
# and 6 and the added combinations, on the default drive reading (rigid_once) and, tagged
# @literal, on the printed sum G_h + G_r + G_s.  Frozen FxLMS runs load
# train_fxlmsad of the same tag; the bench runs the training first.
campaign: paper
description: >
  The dissertation's simulation tests: 1 G sines at 40/60/100/200 Hz with every controller set,
  0.53 G RMS random, the 2 G 10 ms shock, stepped-sine frequency responses from the base and at
  the plant input, FxLMS convergence from zero weights and its training run; both readings of
  the actuator model.
# A controller set declared by the campaign itself: the example plugin (examples/compensated_ff,
# registered as comp_ff), a feedforward fitted to the whole base-to-PES path, against the paper's.
controller_sets:
  compff:
    description: servo + the example plugin comp_ff (beyond the paper)
    controllers: [servo, comp_ff]
defaults:
  drive: rigid_once
  bench:
    seed: 1
runs:
  - profiles: [sine40, sine60, sine100, sine200]
    controllers: [fb, iir, fxlms, dob, dobq400, fxlmsdob, compff]
  - profiles: [random]
    controllers: [fb, iir, fxlms, dob, fxlmsdob, compff]
  - profiles: [shock]
    controllers: [fb, iir, fxlms, dob, fxlmsdob, compff]
  - profiles: [stepped]
    controllers: [fb, iir, fxlms, dob, compff]
  - profiles: [inputfr]
    controllers: [fb, dobq400]
  - profiles: [converge40, converge100, train]
    controllers: [fxlmsad]
  # why the observer rails the DAC: the same runs with an ideal PES converter, and no disturbance at
  # all with and without PES noise
  - profiles: [sine40, sine100, sine200, random, shock]
    controllers: [dobideal]
  # the observer designed to hold on every drive of the shipped population (Q 1500 Hz)
  - profiles: [sine40, sine60, sine100, sine200, random, shock]
    controllers: [dobrobust]
  - profiles: [quiet]
    controllers: [dob, dobnoise, dobq400]
  # the same on the literal reading
  - profiles: [sine40, sine60, sine100, sine200]
    controllers: [fb, iir, fxlms, dob, dobq400, fxlmsdob, compff]
    drive: literal
    tag: literal
  - profiles: [random]
    controllers: [fb, iir, fxlms, dob, fxlmsdob, compff]
    drive: literal
    tag: literal
  - profiles: [shock]
    controllers: [fb, iir, fxlms, dob, fxlmsdob, compff]
    drive: literal
    tag: literal
  - profiles: [stepped]
    controllers: [fb, iir, fxlms, dob, compff]
    drive: literal
    tag: literal
  - profiles: [inputfr]
    controllers: [fb, dobq400]
    drive: literal
    tag: literal
  - profiles: [converge40, converge100, train]
    controllers: [fxlmsad]
    drive: literal
    tag: literal
