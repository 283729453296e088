# campaign
# expect: duration_s | allowed
campaign: bad
runs:
  - profiles: [sine100]
    controllers: [fb]
    bench: {duration_s: -1.0}
