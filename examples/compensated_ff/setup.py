"""ament_python package compensated_ff: what colcon needs beside pyproject.toml, which holds the metadata
(name hdd-compensated-ff, the dependencies, the hdd_bench.controllers entry point) for pip and colcon alike.

colcon's ament_python build runs this file; it adds only the ament index marker and package.xml
(share/), which make the package one that ``ros2 pkg list`` and ament_index_python find.
``pip install -e examples/compensated_ff`` (scripts/ensure-venv) reads the same pyproject.toml.
"""
from setuptools import setup

setup(data_files=[("share/ament_index/resource_index/packages", ["resource/compensated_ff"]),
                  ("share/compensated_ff", ["package.xml"])])
