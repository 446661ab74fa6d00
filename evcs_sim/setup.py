from setuptools import find_packages, setup

package_name = "evcs_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="EV-Shield",
    maintainer_email="evshield@example.com",
    description="Simulated EV charging stations: OCPP 2.1 clients (security profiles 1-3) over a real WebSocket.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "evcs_sim = evcs_sim.main:main",
        ],
    },
)
