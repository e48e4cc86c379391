"""ament_python packaging of vibsync_ros: `pip install -e '.[ros,test]'`, `pip install .` or `colcon build`.

package.xml carries the same name, version, maintainer and licence (test/test_packaging.py
checks that they agree) and the ROS dependency keys; install_requires and the extras are
the PyPI side of the same dependencies.

Executables: on every route the console scripts go to <prefix>/bin/, and a launcher of the same
name goes to <prefix>/lib/vibsync_ros/, where `ros2 run` looks for them (resource/ros2_run/ holds
one link to resource/ros2_run_launcher per console script: test_packaging checks it); the ament
index marker makes `ros2 run` find the prefix on AMENT_PREFIX_PATH.
"""
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.editable_wheel import editable_wheel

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


class EditableWheelWithData(editable_wheel):
    """`pip install -e` with the data files (setuptools' editable wheels leave them out, pypa/setuptools#3399:
    it asks the distribution for has_data, which does not exist), so that the ament index marker and the
    ros2 run launchers are installed on that route too."""

    def _run_install(self, category: str) -> None:
        super()._run_install(category)
        if category == "data" and self.distribution.has_data_files():
            self.run_command("install_data")


ROS = ["ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-rmw-fastrtps-cpp"]
VIZ = ["rerun-sdk>=0.41,<0.42"]
PLOT = ["matplotlib>=3.8"]
CLUSTER = ["distributed>=2024.1"]   # vibsync-sweep --scheduler: runs a study on a Dask cluster
RECORD = ["mcap>=1.1", "mcap-ros2-support>=0.5"]   # vibsync-sim --mcap, the twin's record, vibsync-replay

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
    package_data={PACKAGE: ["msg_definitions/*/msg/*.msg"]},   # the schemas of MCAP recordings
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"lib/{PACKAGE}", sorted(f"resource/ros2_run/{p.name}" for p in (HERE / "resource" / "ros2_run").iterdir())),
        *share_tree("config"),
        *share_tree("launch"),
    ],
    install_requires=["numpy>=1.26", "scipy>=1.11", "pyyaml>=6.0", "numba>=0.59"],
    extras_require={
        "ros": ROS,
        "viz": VIZ,
        "plot": PLOT,
        "cluster": CLUSTER,
        "record": RECORD,
        "test": ["pytest>=8", "sympy>=1.12", "catkin_pkg>=1.0", "ruff>=0.6", *VIZ, *PLOT, *CLUSTER, *RECORD],
    },
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "conveyor_twin = vibsync_ros.ros.twin_node:main",
            "scenario_player = vibsync_ros.ros.scenario_player:main",
            "sync_monitor = vibsync_ros.ros.sync_monitor:main",
            "vibsync-sim = vibsync_ros.sim_cli:main",
            "vibsync-sweep = vibsync_ros.sweep:main",
            "vibsync-plot = vibsync_ros.plot_cli:main",
            "vibsync-status = vibsync_ros.ros.status_cli:main",
            "vibsync-replay = vibsync_ros.ros.replay:main",
            "vibsync-fit = vibsync_ros.fit_cli:main",
        ],
        # The test kit's fixtures (conveyor_twin, sync_monitor) in every pytest run of this environment;
        # loading it imports nothing from ROS (docs/testing.md).
        "pytest11": ["vibsync_ros = vibsync_ros.testing.plugin"],
    },
    cmdclass={"editable_wheel": EditableWheelWithData},
)
