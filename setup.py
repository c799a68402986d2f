"""ament_python build of gatgs_ros: executables go to lib/gatgs_ros for ``ros2 run``."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gatgs_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.xml"))),
        (f"share/{PACKAGE}/models", sorted(glob("models/*.pt") + glob("models/*.npz"))),
        (f"share/{PACKAGE}/scripts", sorted(glob("scripts/*.sh"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="gatgs_ros maintainers",
    maintainer_email="maintainers@gatgs-ros.invalid",
    description="GAT-GS decentralized multi-robot path planning as ROS 2 nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "agent = gatgs_ros.ros.agent_node:main",
            "grid_sim = gatgs_ros.ros.grid_sim_node:main",
            "gatgs = gatgs_ros.cli.main:main",
        ],
    },
)
