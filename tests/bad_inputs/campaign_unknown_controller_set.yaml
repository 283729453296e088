# campaign
# expect: lqg | known
campaign: bad
runs:
  - profiles: [sine100]
    controllers: [lqg]
