from glob import glob

from setuptools import find_packages, setup

package_name = "pamplate_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # The workspace's config/ is the one source of these files: every node's YAML,
        # so that the launcher and the launch file find them in one place.
        ("share/" + package_name + "/config", sorted(glob("../../config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pamplate maintainers",
    maintainer_email="maintainers@pamplate.org",
    description="Launcher, rosbag recorder, experiment report and batch experiments.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "launch = pamplate_bringup.launcher:main",
            "recorder = pamplate_bringup.recorder_node:main",
            "report = pamplate_bringup.report:main",
            "experiments = pamplate_bringup.experiments:main",
            "identify = pamplate_bringup.identify:main",
        ],
    },
)
