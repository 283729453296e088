# campaign
# expect: sine50 | known
campaign: bad
runs:
  - profiles: [sine50]
    controllers: [fb]
