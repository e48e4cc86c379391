"""The launch files (issue 19 §7): their arguments and the nodes they start, run through a small stand-in for
launch and launch_ros (PyPI has neither: launch_ros imports composition_interfaces), and through the real
ones where they are installed (the workspace route). The typing of the arguments is tested directly."""
from __future__ import annotations

import ast
import importlib.util
import os
import re
import runpy
import subprocess
import sys
import types
from pathlib import Path

import pytest

from vibsync_ros.launch_arguments import ARGUMENTS, flag, number, twin_parameters
from vibsync_ros.model.parameters import DEFAULT_PRESET, ParameterError
from vibsync_ros.ros.testing.domains import lease_domain
from vibsync_ros.ros.testing.processes import ros_environment

REPO = Path(__file__).resolve().parents[1]
TWIN_LAUNCH = REPO / "launch" / "conveyor_twin.launch.py"
FLEET_LAUNCH = REPO / "launch" / "fleet.launch.py"
LAUNCH_TEST_EXAMPLE = REPO / "examples" / "launch_test_my_monitor.py"


class Recorded:
    """A stand-in launch entity: what it was constructed with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(Recorded):
    def perform(self, context) -> str:
        return context[self.args[0]]


def stand_in_modules() -> dict[str, types.ModuleType]:
    """launch, launch.actions, ... with the names the launch files use, each a Recorded subclass."""
    names = {"launch": ["LaunchDescription"],
             "launch.actions": ["DeclareLaunchArgument", "OpaqueFunction", "GroupAction", "IncludeLaunchDescription"],
             "launch.substitutions": [], "launch.launch_description_sources": ["PythonLaunchDescriptionSource"],
             "launch_ros": [], "launch_ros.actions": ["Node"]}
    modules = {}
    for module, classes in names.items():
        modules[module] = types.ModuleType(module)
        for name in classes:
            setattr(modules[module], name, type(name, (Recorded,), {}))
    modules["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    return modules


def resolve(value, context):
    return value.perform(context) if isinstance(value, LaunchConfiguration) else value


def launched(path: Path, arguments: dict[str, str], monkeypatch) -> tuple[list[dict], list[Recorded]]:
    """The Node keyword arguments of every node the launch file starts with ``arguments`` (as ros2 launch
    passes them), and every DeclareLaunchArgument, visiting its entities as launch does: declarations give
    defaults, groups scope, includes set their arguments, opaque functions run."""
    for name, module in stand_in_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    nodes: list[dict] = []
    declared: list[Recorded] = []

    def visit(entities, context):
        for entity in entities:
            kind = type(entity).__name__
            if kind == "DeclareLaunchArgument":
                declared.append(entity)
                context.setdefault(entity.args[0], entity.kwargs["default_value"])
            elif kind == "OpaqueFunction":
                visit(entity.kwargs["function"](context), context)
            elif kind == "GroupAction":
                visit(entity.args[0], dict(context))
            elif kind == "IncludeLaunchDescription":
                context.update({k: resolve(v, context) for k, v in entity.kwargs["launch_arguments"]})
                visit(load(Path(entity.args[0].args[0])).args[0], context)
            elif kind == "Node":
                nodes.append(entity.kwargs)

    def load(file: Path):
        return runpy.run_path(str(file))["generate_launch_description"]()
    visit(load(path).args[0], dict(arguments))
    return nodes, declared


def started_nodes(path: Path, arguments: dict[str, str], monkeypatch) -> list[dict]:
    return launched(path, arguments, monkeypatch)[0]


def test_the_twin_launch_declares_every_argument(monkeypatch):
    _, declared = launched(TWIN_LAUNCH, {}, monkeypatch)
    assert [(d.args[0], d.kwargs["default_value"]) for d in declared] == [
        ("preset", DEFAULT_PRESET), ("namespace", ""), ("real_time_factor", "1.0"), ("rerun", "auto"),
        ("publish_clock", "true"), ("params_file", ""), ("monitor", "false")]
    assert all(d.kwargs["description"] for d in declared)


def test_the_defaults_start_the_twin_alone(monkeypatch):
    (twin,) = started_nodes(TWIN_LAUNCH, {}, monkeypatch)
    assert (twin["executable"], twin["namespace"]) == ("conveyor_twin", "")
    assert twin["parameters"] == [{"preset": DEFAULT_PRESET, "real_time_factor": 1.0, "rerun": "auto",
                                   "publish_clock": True}]


def test_every_argument_reaches_the_nodes(monkeypatch, tmp_path):
    params_file = tmp_path / "twin.yaml"
    twin, monitor = started_nodes(TWIN_LAUNCH, {"preset": "fig9_a", "namespace": "line1", "real_time_factor": "2",
                                                "rerun": "off", "publish_clock": "false",
                                                "params_file": str(params_file), "monitor": "true"}, monkeypatch)
    assert twin["parameters"] == [{"preset": "fig9_a", "real_time_factor": 2.0, "rerun": "off",
                                   "publish_clock": False}, str(params_file)]
    assert (monitor["executable"], monitor["namespace"], twin["namespace"]) == ("sync_monitor", "line1", "line1")


def test_the_fleet_starts_two_namespaced_twins_with_one_clock(monkeypatch):
    nodes = started_nodes(FLEET_LAUNCH, {"real_time_factor": "3.0"}, monkeypatch)
    summary = [(n["executable"], n["namespace"], n.get("parameters", [{}])[0].get("publish_clock")) for n in nodes]
    assert summary == [("conveyor_twin", "line1", True), ("sync_monitor", "line1", None),
                       ("conveyor_twin", "line2", False), ("sync_monitor", "line2", None)]
    assert {n["parameters"][0]["real_time_factor"] for n in nodes if "parameters" in n} == {3.0}
    assert {n["parameters"][0]["rerun"] for n in nodes if "parameters" in n} == {"off"}


def test_bad_arguments_name_themselves():
    with pytest.raises(ParameterError, match="launch argument monitor = 'maybe': allowed true or false"):
        flag("monitor", "maybe")
    with pytest.raises(ParameterError, match="launch argument real_time_factor = 'fast': expected a number"):
        number("real_time_factor", "fast")
    with pytest.raises(ParameterError, match="real_time_factor = 'nan': expected a finite number"):
        twin_parameters({a.name: a.default for a in ARGUMENTS} | {"real_time_factor": "nan"})
    assert [flag("x", word) for word in ("True", "1", "yes", "off", "0")] == [True, True, True, False, False]


def test_the_launch_testing_example_starts_the_twin_and_the_monitor():
    tree = ast.parse(LAUNCH_TEST_EXAMPLE.read_text())
    executables = [node.value.value for node in ast.walk(tree) if isinstance(node, ast.keyword)
                   and node.arg == "executable"]
    functions = {node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}
    assert executables == ["conveyor_twin", "sync_monitor"] and "generate_test_description" in functions


needs_launch_ros = pytest.mark.skipif(importlib.util.find_spec("launch_ros") is None,
                                      reason="launch_ros is not installed (the workspace route has it; PyPI does not)")


@needs_launch_ros
def test_the_real_launch_reads_the_arguments():
    description = runpy.run_path(str(TWIN_LAUNCH))["generate_launch_description"]()
    assert [a.name for a in description.get_launch_arguments()] == [a.name for a in ARGUMENTS]


RUN_UNTIL_DESIRED = """\
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription, RegisterEventHandler, Shutdown, TimerAction
from launch.event_handlers import OnProcessIO
from launch.launch_description_sources import PythonLaunchDescriptionSource

def on_output(event):
    if b"state desired" in event.text and "sync_monitor" in event.action.name:
        print("the monitor says desired: shutting down", flush=True)
        return [Shutdown(reason="the monitor says desired")]

service = LaunchService()
service.include_launch_description(LaunchDescription([
    RegisterEventHandler(OnProcessIO(on_stdout=on_output, on_stderr=on_output)),
    IncludeLaunchDescription(PythonLaunchDescriptionSource(sys.argv[1]),
                             launch_arguments=[tuple(a.split(":=", 1)) for a in sys.argv[2:]]),
    TimerAction(period=120.0, actions=[Shutdown(reason="timed out")])]))
sys.exit(service.run())
"""
"""Runs a launch file until sync_monitor reports the desired state (or 120 s pass), then shuts it down."""


@pytest.mark.slow
@needs_launch_ros
def test_the_launch_starts_the_twin_and_its_monitor_and_stops_both_cleanly(tmp_path):
    runner = tmp_path / "run_until_desired.py"
    runner.write_text(RUN_UNTIL_DESIRED)
    with lease_domain() as lease:
        env = ros_environment(lease.domain_id)
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(filter(None, [sys.prefix, env.get("AMENT_PREFIX_PATH")]))
        result = subprocess.run([sys.executable, str(runner), str(TWIN_LAUNCH), "namespace:=line1",
                                 "real_time_factor:=5", "monitor:=true", "rerun:=off"],
                                env=env, capture_output=True, text=True, timeout=300)
    output = re.sub(r"\x1b\[[0-9;]*m", "", result.stdout + result.stderr)
    assert result.returncode == 0, output[-4000:]
    assert "the monitor says desired" in output and "conveyor twin /line1/conveyor_twin running" in output
    assert "real_time_factor = 5," in output and output.count("process has finished cleanly") == 2, output[-4000:]


@pytest.mark.slow
@needs_launch_ros
@pytest.mark.skipif(importlib.util.find_spec("launch_testing") is None,
                    reason="launch_testing is not installed (the workspace route has it; PyPI does not)")
def test_the_launch_testing_example_passes(tmp_path):
    with lease_domain() as lease:
        env = ros_environment(lease.domain_id)
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(filter(None, [sys.prefix, env.get("AMENT_PREFIX_PATH")]))
        result = subprocess.run([sys.executable, "-m", "launch_testing.launch_test", str(LAUNCH_TEST_EXAMPLE)],
                                cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    assert output.count("\nOK") == 2 and "Ran 2 tests" in output and "Ran 1 test" in output, output[-4000:]
