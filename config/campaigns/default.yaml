# The main job's campaign: feedback-only track following on both readings of the actuator
# model (MODEL.md section 1), so the report shows them side by side against the paper.
# Run ids: <profile>_<controller set>[@tag] (EXPERIMENTS.md).
campaign: default
description: >
  Feedback-only track following at the paper's levels (1 G sines at 40/60/100/200 Hz,
  0.53 G RMS uniform random held 1 ms, 2 G 10 ms half-sine shock, stepped sines 10 Hz - 1 kHz)
  on the default drive configuration (rigid_once) and on the literal reading, feedback only
  and with the fixed IIR acceleration feedforward.
defaults:
  drive: rigid_once
  bench:
    seed: 1
runs:
  - profiles: [sine40, sine60, sine100, sine200, random, shock, stepped]
    controllers: [fb]
  - profiles: [sine40, sine60, sine100, sine200, random, shock, stepped]
    controllers: [fb]
    drive: literal
    tag: literal
  # the fixed IIR feedforward on the same sines, so the report shows reductions against fb
  - profiles: [sine40, sine60, sine100, sine200, random, shock]
    controllers: [iir]
  - profiles: [sine40, sine60, sine100, sine200, random, shock]
    controllers: [iir]
    drive: literal
    tag: literal
