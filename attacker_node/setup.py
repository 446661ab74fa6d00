from setuptools import find_packages, setup

package_name = "attacker_node"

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
    description="Load-altering attacker: static step attack answering each PMU frame.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "attacker_node = attacker_node.node:main",
        ],
    },
)
