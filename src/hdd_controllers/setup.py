"""ament_python package hdd_controllers (also installable with pip outside a ROS workspace)."""
from setuptools import find_packages, setup

package_name = "hdd_controllers"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "hdd_common", "hdd_plant", "numpy", "scipy"],
    zip_safe=True,
    maintainer="Virtual drive bench developers",
    maintainer_email="bench@example.invalid",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        # the built-in controllers, registered the way any plugin registers (hdd_common.registry)
        "hdd_bench.controllers": [
            "servo = hdd_controllers.plugins:SERVO",
            "iir_ff = hdd_controllers.plugins:IIR_FF",
            "fxlms_ff = hdd_controllers.plugins:FXLMS_FF",
            "disturbance_observer = hdd_controllers.plugins:DISTURBANCE_OBSERVER",
        ],
        "console_scripts": [
            "servo_node = hdd_controllers.servo_node:main",
            "iir_ff_node = hdd_controllers.iir_ff_node:main",
            "fxlms_ff_node = hdd_controllers.fxlms_ff_node:main",
            "disturbance_observer_node = hdd_controllers.disturbance_observer_node:main",
        ],
    },
)
