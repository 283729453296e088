# campaign
# expect: update_period_s | whole number of base periods
campaign: bad
defaults:
  bench: {sample_time_s: 3.0e-5}
runs:
  - profiles: [sine100]
    controllers: [fxlmsad]
