# campaign
# expect: tag
campaign: bad
runs:
  - profiles: [sine100]
    controllers: [fb]
    tag: "two words"
