from setuptools import find_packages, setup

package_name = "cms_ocpp_bridge"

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
    description="CMS bridge: splits defender commands over EVCS clusters as OCPP 2.1 SetChargingProfile requests and models delay and uncertainty.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cms_ocpp_bridge = cms_ocpp_bridge.node:main",
        ],
    },
)
