from setuptools import setup

package_name = "evshield_base"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools", "numpy"],
    zip_safe=True,
    maintainer="EV-Shield team",
    maintainer_email="evshield@example.org",
    description="EV-Shield topic contract and rclpy node helpers (the base layer of the nodes)",
    license="Apache-2.0",
)
