"""The benchmark's parts run and report consistent quantities (its speeds are never asserted)."""
from hdd_bench.benchmark import deliveries_per_sample, measure_floor, measure_mode


def test_direct_measurement_reports_what_it_wrote_and_read(tmp_path):
    row = measure_mode("direct", 0.02, tmp_path)
    assert row["samples"] == 400 and row["sim_s"] == 400 * 50e-6
    # the full node set records eight sample topics, plus the weights snapshots
    assert row["bag_messages"] >= 8 * 400
    assert row["rtf"] > 0 and row["analysis_msgs_per_s"] > 0 and row["peak_rss_mb"] > 0


def test_floor_ring_closes_once_per_sample():
    row = measure_floor("single", 50)
    # the full set's deliveries: table 2, PES 4, base 2, actuation 1, readings 2, servo 3, FxLMS 2, observer 2
    assert row["samples"] == 50 and row["messages_per_sample"] == len(deliveries_per_sample()) == 18
    assert row["us_per_sample"] > 0


def test_population_throughput_counts_its_runs():
    from hdd_bench.benchmark import measure_population
    row = measure_population(1, drives=1, duration_s=0.06)
    assert row["runs"] == 4 and row["failed"] == 0 and row["runs_per_min"] > 0
