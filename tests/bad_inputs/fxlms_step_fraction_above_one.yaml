# run: sine100 fxlmsad
# expect: step_fraction | allowed
fxlms_ff:
  ros__parameters:
    step_fraction: 2.0
