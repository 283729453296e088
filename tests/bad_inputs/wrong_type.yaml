# run: sine100 fb
# expect: adc.bits | integer
drive_plant:
  ros__parameters:
    adc:
      bits: ten
