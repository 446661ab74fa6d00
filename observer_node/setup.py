from setuptools import find_packages, setup

package_name = "observer_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("share/" + package_name + "/config", ["config/params.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="EV-Shield",
    maintainer_email="evshield@example.com",
    description="Discrete state observer on PMU frames: publishes the state estimate x_hat.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "observer_node = observer_node.node:main",
        ],
    },
)
