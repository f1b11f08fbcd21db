from setuptools import find_packages, setup

package_name = "pamplate_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The workspace's config/ is the one source of these files.
        ("share/" + package_name + "/config", ["../../config/plant.yaml", "../../config/simulator.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pamplate maintainers",
    maintainer_email="maintainers@pamplate.org",
    description="Nonlinear ball-and-plate plant model, sensor models, simulator node and emulated Arduino.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "simulator = pamplate_sim.simulator_node:main",
            "emulated_arduino = pamplate_sim.emulated_arduino:main",
        ],
    },
)
