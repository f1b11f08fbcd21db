from setuptools import find_packages, setup

package_name = "pamplate_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The workspace's config/ is the one source of these files.
        ("share/" + package_name + "/config", ["../../config/driver.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pamplate maintainers",
    maintainer_email="maintainers@pamplate.org",
    description="Arduino Mega bridge for the rig: serial protocol, driver node, calibration.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "driver = pamplate_driver.driver_node:main",
            "calibrate = pamplate_driver.calibrate:main",
        ],
    },
)
