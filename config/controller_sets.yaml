# The controller sets of the paper's experiments: a run id is <profile>_<set>.  Each set names the
# controllers that are active (registered plugins, see `hdd-bench controllers`) and what the set
# sets besides; its parameters are applied after the drive configuration.  A campaign file may
# declare sets of its own under `controller_sets:` in the same form.
#
#   controllers: the active controllers, the servo among them
#   params: {node: {parameter: value}} the set fixes
#   weights_from_run: in a campaign, the run (same tag) whose final FxLMS weights a frozen run loads
fb:
  description: feedback servo only
  controllers: [servo]
iir:
  description: servo + fixed 3rd-order IIR acceleration feedforward
  controllers: [servo, iir_ff]
fxlmsad:
  description: servo + FxLMS adapting from zero weights
  controllers: [servo, fxlms_ff]
  params: {fxlms_ff: {mode: adapt}}
fxlms:
  description: servo + FxLMS with weights trained on the random profile, frozen
  controllers: [servo, fxlms_ff]
  params: {fxlms_ff: {mode: frozen}}
  weights_from_run: train_fxlmsad
dob:
  description: servo + disturbance observer, Q at 5 kHz
  controllers: [servo, disturbance_observer]
  params: {disturbance_observer: {q_cutoff_hz: 5000.0}}
dobq400:
  description: servo + disturbance observer, Q at 400 Hz, PES noise on
  controllers: [servo, disturbance_observer]
  params:
    disturbance_observer: {q_cutoff_hz: 400.0}
    drive_plant: {pes.noise_rms_m: 0.05e-6}
dobrobust:
  description: servo + disturbance observer, Q at 1500 Hz, the highest cut-off that keeps every drive of the shipped population stable with margin (hdd-bench dob-design --population)
  controllers: [servo, disturbance_observer]
  params: {disturbance_observer: {q_cutoff_hz: 1500.0}}
dobideal:
  description: as dob, with an ideal servo ADC (PES not quantized), to show what the 10-bit PES costs
  controllers: [servo, disturbance_observer]
  params:
    disturbance_observer: {q_cutoff_hz: 5000.0}
    drive_plant: {adc.quantize: false}
dobnoise:
  description: as dob, with PES noise on (0.05 um RMS, as dobq400)
  controllers: [servo, disturbance_observer]
  params:
    disturbance_observer: {q_cutoff_hz: 5000.0}
    drive_plant: {pes.noise_rms_m: 0.05e-6}
fxlmsdob:
  description: servo + frozen FxLMS + disturbance observer (beyond the paper)
  controllers: [servo, fxlms_ff, disturbance_observer]
  params:
    fxlms_ff: {mode: frozen}
    disturbance_observer: {q_cutoff_hz: 5000.0}
  weights_from_run: train_fxlmsad
