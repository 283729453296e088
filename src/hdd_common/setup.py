"""ament_python package hdd_common (also installable with pip outside a ROS workspace)."""
from setuptools import find_packages, setup

package_name = "hdd_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "numba", "llvmlite"],
    zip_safe=True,
    maintainer="Virtual drive bench developers",
    maintainer_email="bench@example.invalid",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # one generic node for any registered controller: controller_node NAME --ros-args ...
            "controller_node = hdd_common.controller_node:main",
        ],
    },
)
