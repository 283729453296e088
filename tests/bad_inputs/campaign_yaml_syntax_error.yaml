# campaign
# expect: line
campaign: bad
runs:
  - profiles: [sine100
    controllers: [fb]
