# run: sine100 fxlms
# expect: weights_from | /nonexistent/train_fxlmsad
fxlms_ff:
  ros__parameters:
    weights_from: /nonexistent/train_fxlmsad
