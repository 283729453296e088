# run: sine100 fxlmsad
# expect: update_period_s | whole number of base periods
fxlms_ff:
  ros__parameters:
    update_period_s: 7.5e-5
