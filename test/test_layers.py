"""The layers of the package, read from its source: model/ at the bottom, the offline layer above it, the ROS
wing (vibsync_ros/ros/) above that, and the test kit's public face (vibsync_ros/testing/) on top. No import
runs back up, there is no import cycle between modules, and only the ROS wing imports rclpy or a ROS message
package (every import counts, also one inside a function).

vibsync_ros/testing/ is a layer of its own because pytest loads its plugin in every run of an environment
with the package installed, ROS or not: it drives the ROS wing's nodes (vibsync_ros/ros/testing/), nothing
in the package imports it, and it imports no ROS package itself.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "vibsync_ros"
ROS_MODULES = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs", "rosgraph_msgs",
               "std_srvs", "rcl_interfaces", "builtin_interfaces")
"""Top-level names of the ROS 2 client library and message packages (the model may ask the ament index
where config/ is installed: ament_index_python is not among them)."""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, absolute (relative imports resolved against its package)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}
INTERNAL = {name: {m for m in imports_of(path) if m in MODULES and m != name} for name, path in MODULES.items()}


def layer(name: str) -> int:
    """0: the physics core, 1: the offline layer (scenarios, CLIs, figures, Rerun), 2: the ROS wing, 3: the test
    kit's public face (its pytest plugin)."""
    if name.startswith("vibsync_ros.model"):
        return 0
    if name.startswith("vibsync_ros.testing"):
        return 3
    return 2 if name.startswith("vibsync_ros.ros") else 1


def test_only_the_ros_wing_imports_ros():
    offenders = {name: sorted(m for m in imports_of(path) if m.split(".")[0] in ROS_MODULES)
                 for name, path in MODULES.items() if layer(name) != 2}
    assert {name: found for name, found in offenders.items() if found} == {}


def test_the_ros_wing_holds_the_nodes():
    assert {"vibsync_ros.ros.twin_node", "vibsync_ros.ros.sync_monitor", "vibsync_ros.ros.scenario_player",
            "vibsync_ros.ros.status_cli"} <= set(MODULES)
    assert any(m.startswith("rclpy") for m in imports_of(MODULES["vibsync_ros.ros.twin_node"]))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_import_runs_back_up(name):
    upward = sorted(m for m in INTERNAL[name] if layer(m) > layer(name)
                    and m not in ("vibsync_ros", "vibsync_ros.ros"))
    assert upward == [], f"{name} (layer {layer(name)}) imports {upward}"


def test_no_import_cycle_between_modules():
    edges = {name: {m for m in targets if not MODULES[m].name == "__init__.py"} for name, targets in INTERNAL.items()}
    state: dict[str, int] = {}

    def cycle_from(name, path):
        state[name] = 1
        for target in sorted(edges[name]):
            if state.get(target) == 1:
                return [*path, name, target]
            if target not in state and (found := cycle_from(target, [*path, name])):
                return found
        state[name] = 2
        return None

    cycles = [found for name in sorted(edges) if name not in state and (found := cycle_from(name, []))]
    assert cycles == []


def test_the_import_reader_resolves_relative_imports():
    """The checks above can fail: a relative import two levels up is resolved to the module it names."""
    source = PACKAGE / "model" / "analysis.py"
    assert "vibsync_ros.model.parameters" in imports_of(source)
    assert layer("vibsync_ros.ros.interface") > layer("vibsync_ros.scenario") > layer("vibsync_ros.model.fast")
    stepper_imports = imports_of(MODULES["vibsync_ros.ros.stepper"])
    assert {"vibsync_ros.scenario", "vibsync_ros.model.estimator", "vibsync_ros.ros.pacing"} <= stepper_imports


@pytest.mark.parametrize("name", ["vibsync_ros.ros.stepper", "vibsync_ros.ros.pacing"])
def test_the_stepping_thread_needs_no_ros(name):
    """The stepper and its pacing import no ROS package (test_stepper.py drives them with fakes)."""
    assert sorted(m for m in imports_of(MODULES[name]) if m.split(".")[0] in ROS_MODULES) == []
