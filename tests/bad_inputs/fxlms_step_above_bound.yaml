# run: sine100 fxlmsad
# expect: mu | bound
fxlms_ff:
  ros__parameters:
    mu: 1.0e+9
