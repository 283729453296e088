"""Declared parameters of the shaker node, and the named profiles of the paper's experiments."""
from hdd_common.params import Param, Schema

from .profiles import KINDS

SHAKER = Schema("shaker", "rotary shake table: test signal in G of tangential base acceleration", (
    Param("sample_time_s", "float", 50e-6, "s", "sample period of the excitation", min=1e-6, max=1e-3),
    Param("seed", "int", 3, "1", "seed of random profiles and multisine phases; the bench sets it per run", min=0),
    Param("g_radius_m", "float", 70e-3, "m",
          "radius at which a level in G is tangential acceleration (r = l_h, the head's moment arm)", min=0, min_open=True),
    Param("washout_hz", "float", 1.0, "Hz",
          "high-pass keeping the table's velocity and stroke bounded (0 = off)", min=0, max=5.0),
    Param("profile.kind", "str", "sine", "", "signal shape", choices=KINDS),
    Param("profile.target", "str", "base", "",
          "base = table acceleration; plant_input = volts added at the DAC output; track = metres added to the "
          "track's position (the runout profile)", choices=("base", "plant_input", "track")),
    Param("profile.amplitude_g", "float", 1.0, "G", "0-to-peak level of sine-type profiles", min=0),
    Param("profile.amplitude_v", "float", 0.05, "V", "0-to-peak level when the target is the plant input", min=0),
    Param("profile.freq_hz", "float", 100.0, "Hz", "frequency of sine and quiet_then_sine", min=0, min_open=True),
    Param("profile.freqs_hz", "float_list", [40.0, 100.0], "Hz", "frequencies of a multisine", min=0, min_open=True),
    Param("profile.amplitudes_g", "float_list", [0.5, 0.5], "G", "levels of a multisine, one per frequency", min=0),
    Param("profile.f_start_hz", "float", 10.0, "Hz", "first frequency of stepped and swept sines", min=0, min_open=True),
    Param("profile.f_stop_hz", "float", 1000.0, "Hz", "last frequency of stepped and swept sines", min=0, min_open=True),
    Param("profile.points", "int", 24, "1", "number of stepped-sine frequencies on a log grid (>= 20 for a response)",
          min=1, max=1000),
    Param("profile.dwell_s", "float", 0.1, "s", "minimum dwell per stepped-sine frequency", min=0, min_open=True),
    Param("profile.min_cycles", "int", 8, "1", "minimum whole cycles per stepped-sine dwell", min=1),
    Param("profile.sweep_s", "float", 2.0, "s", "duration of one logarithmic sweep", min=0, min_open=True),
    Param("profile.rms_g", "float", 0.53, "G", "RMS level of random profiles (the paper: 0.53 G RMS)", min=0),
    Param("profile.rms_v", "float", 0.02, "V", "RMS level of random profiles on the plant input", min=0),
    Param("profile.hold_s", "float", 1e-3, "s",
          "update period of uniform random (unstated; 1 ms reproduces 1.28 um RMS); a multiple of Ts",
          min=0, min_open=True),
    Param("profile.band_hz", "float_list", [20.0, 1000.0], "Hz", "pass band of band-limited random", min=0,
          min_open=True),
    Param("profile.peak_g", "float", 2.0, "G", "half-sine shock peak (operating spec 2 G, non-operating 20 G)", min=0),
    Param("profile.pulse_s", "float", 10e-3, "s", "half-sine shock duration", min=0, min_open=True),
    Param("profile.start_s", "float", 0.05, "s", "time of the shock's onset", min=0),
    Param("profile.quiet_s", "float", 0.2, "s", "quiet period before the sine of quiet_then_sine", min=0),
    Param("profile.spindle_hz", "float", 60.0, "Hz",
          "spindle frequency of the runout profile: the 5.25-inch drive spins at 3600 rpm", min=0, min_open=True),
    Param("profile.runout_amplitudes_m", "float_list", [2e-6, 0.5e-6, 0.2e-6], "m",
          "0-to-peak repeatable runout at harmonics 1..N of the spindle frequency: 2 um at the fundamental "
          "(about 1/6 of the 12.7 um track pitch at 2000 tpi: the disk stack's eccentricity on its spindle), "
          "falling off over the harmonics (disk and clamp distortion); the feedback loop leaves about one PES "
          "ADC count (0.09 um) of each", min=0),
    Param("profile.runout_phases_deg", "float_list", [0.0, 0.0, 0.0], "deg",
          "phase of each runout harmonic at t = 0, one per entry of profile.runout_amplitudes_m"),
    Param("profile.accept_level_g", "float", 1.0, "G",
          "highest vibration level run without complaint (0-to-peak; sqrt(2) x RMS for random): the drive's "
          "operating spec is 0.25 G, the paper tested at 1 G; raise it to run beyond on purpose", min=0),
    Param("profile.accept_shock_g", "float", 2.0, "G",
          "highest shock peak run without complaint (operating spec 2 G, non-operating 20 G)", min=0),
))

# Named profiles of the paper's experiments: shaker parameters, plus the run's default length and
# analysed window (bench.duration_s, bench.settle_s; None = the profile's own length).
PROFILES: dict[str, dict] = {
    **{f"sine{f}": {"shaker": {"profile.kind": "sine", "profile.freq_hz": float(f)}, "bench": {"duration_s": 1.0}}
       for f in (40, 60, 100, 200)},
    "random": {"shaker": {"profile.kind": "random_uniform"}, "bench": {"duration_s": 4.0}},
    "random_band": {"shaker": {"profile.kind": "random_band"}, "bench": {"duration_s": 4.0}},
    "multisine": {"shaker": {"profile.kind": "multisine"}, "bench": {"duration_s": 1.0}},
    # the drive sits still until the pulse, so the window starts at 0 and holds the whole event
    "shock": {"shaker": {"profile.kind": "shock"}, "bench": {"duration_s": 0.3, "settle_s": 0.0}},
    "stepped": {"shaker": {"profile.kind": "stepped"}, "bench": {"duration_s": None}},
    "sweep": {"shaker": {"profile.kind": "sweep"}, "bench": {"duration_s": 2.2}},
    "inputfr": {"shaker": {"profile.kind": "stepped", "profile.target": "plant_input"}, "bench": {"duration_s": None}},
    "converge40": {"shaker": {"profile.kind": "quiet_then_sine", "profile.freq_hz": 40.0},
                   "bench": {"duration_s": 2.0, "settle_s": 0.0}},
    "converge100": {"shaker": {"profile.kind": "quiet_then_sine", "profile.freq_hz": 100.0},
                    "bench": {"duration_s": 2.0, "settle_s": 0.0}},
    "train": {"shaker": {"profile.kind": "random_uniform"}, "bench": {"duration_s": 20.0}},
    # no disturbance at all: what the loop does on its converters and noise alone (long enough to
    # see the observer rail the DAC on PES noise; at Q 5 kHz it runs away within the first second)
    "quiet": {"shaker": {"profile.kind": "sine", "profile.amplitude_g": 0.0}, "bench": {"duration_s": 0.5}},
    # the track's repeatable runout at the spindle frequency and its harmonics; the table stands still
    "runout": {"shaker": {"profile.kind": "runout", "profile.target": "track"}, "bench": {"duration_s": 1.0}},
}
