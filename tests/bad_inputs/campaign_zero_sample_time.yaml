# campaign
# expect: sample_time_s | allowed
campaign: bad
defaults:
  bench: {sample_time_s: 0.0}
runs:
  - profiles: [sine100]
    controllers: [fb]
