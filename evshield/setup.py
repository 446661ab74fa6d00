from glob import glob

from setuptools import setup

package_name = "evshield"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["fastdds_profile.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/layouts", glob("layouts/*.json")),
    ],
    install_requires=["setuptools", "numpy", "pyyaml", "matplotlib", "rosbags", "mcap",
                      "mcap-ros2-support", "foxglove-sdk"],
    zip_safe=True,
    maintainer="EV-Shield team",
    maintainer_email="evshield@example.org",
    description="EV-Shield launcher, recorder, replay, metrics and plots",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "evshield = evshield.cli:main",
            "evshield_recorder = evshield.recorder:main",
            "evshield_live = evshield.live:main",
        ],
    },
)
