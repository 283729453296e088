"""Each dependency the project works around is the version the workaround was written for: one
test per dependency, failing with what to re-check when the installed version differs."""


def test_rclpy_is_the_version_its_workarounds_were_written_for():
    """hdd_common.rclpy_compat holds the workarounds for one rclpy; another one must be re-checked."""
    from importlib.metadata import PackageNotFoundError, packages_distributions, version

    from hdd_common import rclpy_compat
    dist = rclpy_compat.RCLPY_DISTRIBUTION
    providers = packages_distributions().get("rclpy", [])
    assert dist in providers, (f"hdd_common.rclpy_compat names {dist!r} as the distribution of rclpy, but rclpy "
                               f"comes from {providers}: set RCLPY_DISTRIBUTION and re-check its workarounds")
    try:
        installed = version(dist)
    except PackageNotFoundError:      # listed above but without metadata: a broken install
        installed = "not installed"
    recheck = "\n  - ".join(rclpy_compat.RECHECK)
    assert installed == rclpy_compat.RCLPY_VERSION, (
        f"{dist} {installed} is installed, but hdd_common.rclpy_compat was written for {rclpy_compat.RCLPY_VERSION}: "
        f"re-check each of its workarounds against the new rclpy, then set RCLPY_VERSION to it:"
        f"\n  - {recheck}")


def test_rosbags_is_the_version_its_workarounds_were_written_for():
    """hdd_bench.bags.rosbags_compat holds the workarounds for one rosbags; another one must be re-checked."""
    from importlib.metadata import version

    from hdd_bench.bags import rosbags_compat
    written_for = rosbags_compat.ROSBAGS_VERSION
    assert f"rosbags {written_for}" in rosbags_compat.__doc__, (
        f"hdd_bench.bags.rosbags_compat's docstring does not say it was written for rosbags {written_for} "
        f"(its ROSBAGS_VERSION): make the two say the same")
    installed = version("rosbags")
    recheck = "\n  - ".join(rosbags_compat.RECHECK)
    assert installed == written_for, (
        f"rosbags {installed} is installed, but hdd_bench.bags.rosbags_compat was written for {written_for}: "
        f"re-check each of its workarounds against the new rosbags (tests/test_bag.py reads every kind of bag "
        f"back with it), then set ROSBAGS_VERSION and the docstring's version to it:\n  - {recheck}")
