# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.
bench:
  ros__parameters:
    # base sample period Ts shared by every node (20 kHz); allowed: a number >= 1e-06 and <= 0.001 [s]
    sample_time_s: 5.0e-05
    # run seed; every node's generator is seeded from it; allowed: an integer >= 0
    seed: 1
    # run length in simulated time (0 = the profile's default); allowed: a number >= 0 [s]
    duration_s: 0.0
    # start of the analysed window (transients excluded); allowed: a number >= 0 [s]
    settle_s: 0.2
    # named drive configuration: config/drives/<name>.yaml, or a path; allowed: a string
    drive: rigid_once
    # a |PES| beyond this stops the run as diverged (a track is 12.7 um at 2000 tpi; fb shock peaks ~10 um); allowed: a number > 0 [m]
    pes_limit_m: 0.0001
    # graph modes: a run with no new sample for this long (wall time) stops as stalled, naming the node; allowed: a number >= 0.5 [s]
    stall_timeout_s: 10.0
    # what a campaign does after a failed run: go on with the next run, or stop (the rest are recorded as not run); allowed: one of 'continue', 'stop'
    on_failure: continue
    # a run whose DAC clipped: 'warn' names it in the status record, 'fail' fails the run; allowed: one of 'warn', 'fail'
    dac_saturation: warn
    # refuse a run whose estimated bag (every topic, every sample, 5 % margin) exceeds the free space of the output folder's disk; false runs it anyway and a full disk stops it; allowed: true or false
    check_disk: true
    # the bag's sample chunks as written (none: the largest bag, the fastest to write where the disk keeps up), or compressed with MCAP's own chunk compression, which rosbags, the mcap library and MCAP viewers read: lz4 (under half the bytes, for more CPU on the recorder) or zstd (smaller still, for more CPU still); sizes and costs in docs/performance.md; allowed: one of 'none', 'lz4', 'zstd'
    bag_compression: none
    # run a configuration whose linearized closed loop is unstable (refused before the run otherwise); the PES limit then stops it; allowed: true or false
    allow_unstable: false
    # for a loop with an in-loop controller that declares no linear model: how long the pre-run check follows the linearized loop's impulse response (it must decay over the second half); allowed: a number >= 0.01 and <= 30 [s]
    stability_horizon_s: 1.0
