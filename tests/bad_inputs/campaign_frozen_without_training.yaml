# campaign
# expect: train_fxlmsad
campaign: bad
runs:
  - profiles: [sine40]
    controllers: [fxlms]
