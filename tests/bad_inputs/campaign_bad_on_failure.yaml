# campaign
# expect: on_failure | continue
campaign: bad
defaults:
  bench: {on_failure: halt}
runs:
  - profiles: [sine100]
    controllers: [fb]
