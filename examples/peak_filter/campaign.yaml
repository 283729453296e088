# Example campaign for the peak filter plugin (pip install -e examples/peak_filter first):
#   .venv/bin/hdd-bench campaign examples/peak_filter/campaign.yaml --out bags/peak_filter
# 8 runs of 0.5 s each (4 simulated seconds, about 70 MB of bags), a few seconds in direct mode.
campaign: peak_filter
description: >
  The peak filter beside the servo against feedback only: on the repeatable runout (the track
  moving at the 60 Hz spindle frequency and its harmonics; the filter sits on the fundamental) and
  on the 100 Hz and 40 Hz base sines, each with f0 taken from the profile and 20 dB more feedback
  there, then the band's width swept on the runout.  A wider band settles faster, and lifts the
  sensitivity |S| more beside it: with 5 Hz the runout's harmonics at 120 and 180 Hz come out
  larger than with feedback alone.
controller_sets:
  pf:
    description: servo + peak filter (f0 from the profile, 20 dB, 5 Hz wide)
    controllers: [servo, peak_filter]
defaults:
  bench: {duration_s: 0.5, settle_s: 0.2}     # 0.3 s analysed, after the filter has settled
runs:
  - profiles: [sine100, sine40]
    controllers: [fb, pf]
  - profiles: [runout]
    controllers: [fb]
  # run ids runout_pf~width_hz=1, ~width_hz=5, ~width_hz=20; each is compared with runout_fb
  - profiles: [runout]
    controllers: [pf]
    sweep: {peak_filter.width_hz: [1, 5, 20]}
