from setuptools import find_packages, setup

package_name = "pamplate_runtime"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The workspace's config/ is the one source of the profile.
        ("share/" + package_name + "/config", ["../../config/fastdds_loopback.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pamplate maintainers",
    maintainer_email="maintainers@pamplate.org",
    description="Node start-up, real-time scheduling, spinning and parameter declaration shared by the pamplate nodes.",
    license="Apache-2.0",
)
