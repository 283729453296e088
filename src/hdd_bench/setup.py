"""ament_python package hdd_bench (also installable with pip outside a ROS workspace)."""
from pathlib import Path

from setuptools import find_packages, setup

package_name = "hdd_bench"
HERE = Path(__file__).resolve().parent


def config_data_files() -> list[tuple[str, list[str]]]:
    """Every file of the repository's config/ for share/hdd_bench/config/, one entry per folder.

    Read through the ``config`` symlink beside this file (it points at ../../config): data_files
    must be relative to this folder, and colcon's --symlink-install re-creates each source path
    inside its build folder, where a ``../..`` path would land outside it.  A glob, so a new drive,
    parameter file or campaign is installed without editing this list.
    """
    folders: dict[str, list[str]] = {}
    for f in sorted((HERE / "config").rglob("*")):
        if f.is_file():
            rel = f.relative_to(HERE)
            folders.setdefault(f"share/{package_name}/{rel.parent.as_posix()}", []).append(rel.as_posix())
    if not folders:
        raise SystemExit(f"{HERE / 'config'}: no config files; it should be a symlink to the repository's config/")
    return sorted(folders.items())

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *config_data_files(),
    ],
    install_requires=["setuptools", "hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker",
                      "numpy", "numba", "scipy", "matplotlib", "PyYAML", "rosbags", "mcap",
                      "lz4", "zstandard", "dask[distributed]", "control", "markdown-it-py",
                      "websockets", "fsspec", "s3fs"],
    zip_safe=True,
    maintainer="Virtual drive bench developers",
    maintainer_email="bench@example.invalid",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hdd-bench = hdd_bench.cli.commands:main",
            "hdd-launch = hdd_bench.cli.launch:main",
            "bench_node = hdd_bench.cli.launch:bench_main",
        ],
    },
)
