"""ament_python packaging of vibsync_ros: `pip install -e '.[ros,test]'` or `colcon build`.

package.xml carries the same name, version, maintainer and licence (test/test_packaging.py
checks that they agree) and the ROS dependency keys; install_requires and the extras are
the PyPI side of the same dependencies.
"""
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "vibsync_ros"
HERE = Path(__file__).resolve().parent


def share_tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install every file under ``folder`` into share/<package>/, keeping sub-folders."""
    groups: dict[str, list[str]] = {}
    for path in sorted((HERE / folder).rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            relative = path.relative_to(HERE)
            groups.setdefault(f"share/{PACKAGE}/{relative.parent.as_posix()}", []).append(relative.as_posix())
    return sorted(groups.items())


ROS = ["ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-rmw-fastrtps-cpp"]
VIZ = ["rerun-sdk>=0.41,<0.42"]
PLOT = ["matplotlib>=3.8"]
CLUSTER = ["distributed>=2024.1"]   # vibsync-sweep --scheduler: runs a study on a Dask cluster

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Digital twin of a two-vibrator conveyor: self-synchronization of the unbalanced rotors, "
                "inverter speed ramps and load torques, over ROS 2 topics.",
    maintainer="vibsync_ros maintainers",
    maintainer_email="maintainers@vibsync-ros.example",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share_tree("config"),
        *share_tree("launch"),
    ],
    install_requires=["numpy>=1.26", "scipy>=1.11", "pyyaml>=6.0", "numba>=0.59"],
    extras_require={
        "ros": ROS,
        "viz": VIZ,
        "plot": PLOT,
        "cluster": CLUSTER,
        "test": ["pytest>=8", "sympy>=1.12", "catkin_pkg>=1.0", *VIZ, *PLOT, *CLUSTER],
    },
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "conveyor_twin = vibsync_ros.node:main",
            "scenario_player = vibsync_ros.scenario_player:main",
            "sync_monitor = vibsync_ros.sync_monitor:main",
            "vibsync-sim = vibsync_ros.sim_cli:main",
            "vibsync-sweep = vibsync_ros.sweep:main",
            "vibsync-plot = vibsync_ros.plot_cli:main",
            "vibsync-status = vibsync_ros.status_cli:main",
        ],
    },
)
