# run: sine100 fxlmsad
# expect: update_period_s | allowed
fxlms_ff:
  ros__parameters:
    update_period_s: -1.0e-4
