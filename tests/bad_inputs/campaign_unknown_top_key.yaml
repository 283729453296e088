# campaign
# expect: campaing
campaing: typo
runs:
  - profiles: [sine100]
    controllers: [fb]
