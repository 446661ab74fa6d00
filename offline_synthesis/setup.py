from setuptools import setup

package_name = "offline_synthesis"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["case/*", "gains/*", "fleet/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    python_requires=">=3.12",
    install_requires=["setuptools", "numpy", "scipy", "cvxpy", "clarabel", "scs", "control",
                      "slycot", "andes", "pyyaml", "threadpoolctl"],
    zip_safe=False,
    maintainer="EV-Shield team",
    maintainer_email="evshield@example.org",
    description="EV-Shield offline numerics: New England 39-bus case, linearization, Hankel "
                "reduction, observer and LMI gain synthesis (no ROS)",
    license="Apache-2.0",
)
