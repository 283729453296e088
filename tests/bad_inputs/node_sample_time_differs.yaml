# run: sine100 fb
# expect: sample_time_s | bench.sample_time_s
accel_pair:
  ros__parameters:
    sample_time_s: 1.0e-4
