# campaign
# expect: controllers
campaign: bad
runs:
  - profiles: [sine100]
    controllers: 5
