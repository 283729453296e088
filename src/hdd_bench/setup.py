"""ament_python package hdd_bench (also installable with pip outside a ROS workspace)."""
from setuptools import find_packages, setup

package_name = "hdd_bench"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "numpy", "scipy", "matplotlib", "PyYAML", "rosbags", "mcap", "markdown-it-py"],
    zip_safe=True,
    maintainer="Virtual drive bench developers",
    maintainer_email="bench@example.invalid",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hdd-bench = hdd_bench.cli:main",
            "hdd-launch = hdd_bench.launcher:main",
            "bench_node = hdd_bench.launcher:bench_main",
        ],
    },
)
