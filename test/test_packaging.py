"""Packaging: the layer rule, package.xml against setup.py, installed data files, README against CI.

The physics core (vibsync_ros.model) must import neither rclpy nor rerun, so that it runs
where ROS or Rerun cannot be installed; package.xml (colcon, rosdep) and setup.py (pip)
must describe the same package; a regular install must ship config/ and launch/ where
config_dir() and `ros2 launch` look for them; CI must run the README's test command.
"""
from __future__ import annotations

import ast
import importlib
import importlib.metadata
import importlib.util
import json
import os
import re
import runpy
import shutil
import subprocess
import sys
import sysconfig
import warnings
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from unittest import mock

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "vibsync_ros"
FORBIDDEN_IN_MODEL = ("rclpy", "rerun")

# Third-party Python imports: (rosdep key in package.xml or None for pip-only, PyPI requirement name).
PYTHON_DEPENDENCIES = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "pyyaml"),
    "numba": ("python3-numba", "numba"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "rerun": (None, "rerun-sdk"),
    "distributed": (None, "distributed"),   # vibsync-sweep --scheduler (extra cluster), pip only
    "mcap": (None, "mcap"),                 # MCAP recording and replay (extra record), pip only
    "mcap_ros2": (None, "mcap-ros2-support"),
    "pytest": (None, "pytest"),   # only the test kit's plugin, which pytest itself loads (test extra, <test_depend>)
}
# ROS packages imported only by the launch file (not on PyPI: the ros extra cannot bring them).
LAUNCH_ONLY = {"launch", "launch_ros"}

LAYER_CHECK = r"""
import importlib, json, pkgutil, sys
{preload}
import vibsync_ros.model as model
names = [m.name for m in pkgutil.walk_packages(model.__path__, model.__name__ + ".")]
for name in names:
    importlib.import_module(name)
forbidden = sorted(m for m in sys.modules if m.split(".")[0] in {forbidden!r})
print(json.dumps(dict(imported=names, forbidden=forbidden)))
"""


def _model_imports(preload: str = "") -> dict:
    """Import vibsync_ros.model and every module under it in a fresh interpreter; report sys.modules."""
    code = LAYER_CHECK.format(preload=preload, forbidden=FORBIDDEN_IN_MODEL)
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_physics_core_imports_neither_rclpy_nor_rerun():
    report = _model_imports()
    assert "vibsync_ros.model.simulation" in report["imported"], report["imported"]
    assert report["forbidden"] == [], (
        f"vibsync_ros.model must not import {FORBIDDEN_IN_MODEL}; imported: {report['forbidden']}")


def test_layer_check_sees_a_forbidden_import():
    pytest.importorskip("rclpy")
    assert "rclpy" in _model_imports(preload="import rclpy")["forbidden"]


# --- package.xml against setup.py ---------------------------------------------------------

def _setup_kwargs() -> dict:
    """The keyword arguments setup.py passes to setuptools.setup(), without building anything."""
    with warnings.catch_warnings(), mock.patch("setuptools.setup") as setup:
        warnings.simplefilter("ignore")  # "Setuptools is replacing distutils" on import
        runpy.run_path(str(REPO / "setup.py"), run_name="__main__")
    return setup.call_args.kwargs


def _package_xml() -> ElementTree.Element:
    return ElementTree.parse(REPO / "package.xml").getroot()


def _requirement_name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower()


def _third_party_imports(paths: list[Path]) -> set[str]:
    """Top-level names imported (absolutely) by the given Python files, less the stdlib and vibsync_ros."""
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {PACKAGE}


def _package_sources() -> list[Path]:
    return sorted((REPO / PACKAGE).rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))


def test_catkin_pkg_accepts_package_xml():
    """colcon silently builds a package that catkin_pkg rejects as a plain Python package."""
    catkin_package = pytest.importorskip("catkin_pkg.package")
    package = catkin_package.parse_package(str(REPO / "package.xml"))  # validates, raises InvalidPackage
    assert package.package_format == 3
    assert package.get_build_type() == "ament_python"


def test_package_xml_and_setup_py_agree():
    xml, kwargs = _package_xml(), _setup_kwargs()
    maintainer = xml.find("maintainer")
    assert kwargs["name"] == xml.findtext("name") == PACKAGE
    assert kwargs["version"] == xml.findtext("version")
    assert kwargs["description"] == xml.findtext("description")
    assert kwargs["maintainer"] == maintainer.text
    assert kwargs["maintainer_email"] == maintainer.get("email")
    assert kwargs["license"] == xml.findtext("license")


def test_every_import_is_a_declared_dependency():
    """Each third-party import of the package and launch file is in package.xml and, where on PyPI, in setup.py."""
    kwargs = _setup_kwargs()
    exec_depends = {element.text for element in _package_xml().iter("exec_depend")}
    requirements = {_requirement_name(r) for r in kwargs["install_requires"]}
    requirements |= {_requirement_name(r) for extra in kwargs["extras_require"].values() for r in extra}
    missing = []
    for name in sorted(_third_party_imports(_package_sources())):
        rosdep_key, pypi_name = PYTHON_DEPENDENCIES.get(name, (name, None))
        if rosdep_key is not None and rosdep_key not in exec_depends:
            missing.append(f"package.xml lacks <exec_depend>{rosdep_key}</exec_depend> (import {name})")
        if pypi_name is not None and pypi_name not in requirements:
            missing.append(f"setup.py lacks the requirement '{pypi_name}' (import {name})")
    assert not missing, "\n".join(missing)


def test_ros_imports_come_with_the_ros_extra():
    """Every ROS package the code imports (the launch file aside) is importable after pip install '.[ros]'."""
    pytest.importorskip("rclpy")
    ros_packages = _third_party_imports(_package_sources()) - set(PYTHON_DEPENDENCIES) - LAUNCH_ONLY
    unavailable = [name for name in sorted(ros_packages) if importlib.util.find_spec(name) is None]
    assert not unavailable, f"imported but not installed by the 'ros' extra: {unavailable}"


def _console_scripts() -> dict[str, str]:
    entries = _setup_kwargs()["entry_points"]["console_scripts"]
    return dict(tuple(part.strip() for part in entry.split("=")) for entry in entries)


def test_console_scripts_point_at_callables():
    required = {"conveyor_twin", "scenario_player", "vibsync-sim", "vibsync-plot"}
    scripts = _console_scripts()
    assert required <= set(scripts), f"missing console scripts: {sorted(required - set(scripts))}"
    for script, target in scripts.items():
        module_name, function = target.split(":")
        if module_name == f"{PACKAGE}.node":
            pytest.importorskip("rclpy")
        module = importlib.import_module(module_name)
        assert callable(getattr(module, function, None)), f"console script {script}: {target} is not a function"


def test_installed_metadata_matches_setup_py():
    """A stale `pip install -e .` (entry points changed since) shows here; rerun the set-up command."""
    try:
        installed = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("vibsync_ros is not pip-installed in this environment")
    scripts = {ep.name: ep.value for ep in installed.entry_points if ep.group == "console_scripts"}
    assert scripts == _console_scripts()
    assert installed.version == _setup_kwargs()["version"]


# --- a regular install ships config/ and launch/ -------------------------------------------

def _files_under(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"}


def _own_install() -> list[str]:
    """Files of the vibsync_ros distribution installed in this environment (empty if none)."""
    try:
        return sorted(str(f) for f in importlib.metadata.distribution(PACKAGE).files or [])
    except importlib.metadata.PackageNotFoundError:
        return []


def _pip_install_copy(work: Path, *options: str) -> Path:
    """`pip install --prefix` of a copy of the sources (the work tree stays untouched); returns the prefix.

    --ignore-installed: without it pip first uninstalls this environment's own (editable)
    vibsync_ros, console scripts included, and the tests after this one would lose them.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # setuptools' distutils shim warns when pip is looked up
        if importlib.util.find_spec("pip") is None:
            pytest.skip("pip is not installed in this environment")
    source = work / "src"
    source.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("setup.py", "pyproject.toml", "package.xml"):
        shutil.copy2(REPO / name, source / name)
    for folder in (PACKAGE, "config", "launch", "resource"):
        shutil.copytree(REPO / folder, source / folder, ignore=ignore, symlinks=True)
    prefix = work / "prefix"
    own_install_before = _own_install()
    result = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--ignore-installed",
                             "--no-input", "--quiet", "--prefix", str(prefix), *options, str(source)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert _own_install() == own_install_before, "pip removed this environment's own vibsync_ros"
    return prefix


@pytest.fixture(scope="module")
def prefix_install(tmp_path_factory) -> Path:
    """A regular install (`pip install .`) into a prefix of its own."""
    return _pip_install_copy(tmp_path_factory.mktemp("install"))


@pytest.fixture(scope="module")
def editable_install(tmp_path_factory) -> Path:
    """An editable install (`pip install -e .`, the README's route) into a prefix of its own."""
    return _pip_install_copy(tmp_path_factory.mktemp("editable"), "--editable")


@pytest.mark.slow
def test_install_ships_config_launch_and_ament_marker(prefix_install):
    share = prefix_install / "share" / PACKAGE
    for folder in ("config", "launch"):
        expected = _files_under(REPO / folder)
        assert expected, f"{folder}/ is empty in the source tree"
        missing = expected - _files_under(share / folder)
        assert not missing, f"not installed: {sorted(missing)}"
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    assert (prefix_install / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    for script in _console_scripts():
        assert (prefix_install / "bin" / script).is_file(), f"console script {script} not installed"
        assert os.access(prefix_install / "lib" / PACKAGE / script, os.X_OK), f"no ros2 run launcher {script}"


@pytest.mark.slow
def test_installed_package_finds_its_config(prefix_install, tmp_path):
    """config_dir() of a non-editable install is <prefix>/share/vibsync_ros/config, with no ament index."""
    site = Path(sysconfig.get_path("purelib", vars={"base": str(prefix_install)}))
    code = ("import json, vibsync_ros.model.parameters as p; p.load_preset(p.DEFAULT_PRESET); "
            "print(json.dumps([p.__file__, str(p.config_dir()), p.preset_names()]))")
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    env["PYTHONPATH"] = str(site)
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    module_file, config, presets = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(module_file).is_relative_to(site)
    assert Path(config) == prefix_install / "share" / PACKAGE / "config"
    assert presets == sorted(p.stem for p in (REPO / "config" / "presets").glob("*.yaml") if not p.stem.startswith("_"))


# --- `ros2 run` on the pip route --------------------------------------------------------------

ROS2RUN_RESOLUTION = r"""
import json, os, sys
from ament_index_python.packages import get_package_prefix
prefix = get_package_prefix(sys.argv[1])
base = os.path.join(prefix, "lib", sys.argv[1])
found = []
for folder, subfolders, files in os.walk(base):   # as ros2run.api.get_executable_paths
    subfolders[:] = sorted(d for d in subfolders if not d.startswith("."))
    found += [os.path.join(folder, f) for f in sorted(files) if os.access(os.path.join(folder, f), os.X_OK)]
print(json.dumps([prefix, found]))
"""


def test_every_console_script_has_a_ros2_run_launcher():
    launchers = REPO / "resource" / "ros2_run"
    assert sorted(p.name for p in launchers.iterdir()) == sorted(_console_scripts())
    for path in launchers.iterdir():
        assert path.resolve() == (REPO / "resource" / "ros2_run_launcher").resolve(), path
    assert os.access(REPO / "resource" / "ros2_run_launcher", os.X_OK)


@pytest.mark.slow
@pytest.mark.parametrize("install", ["prefix_install", "editable_install"], ids=["regular", "editable"])
def test_ros2_run_finds_and_runs_the_executables(install, request, tmp_path):
    """ros2run resolves `ros2 run vibsync_ros NAME` to an executable <prefix>/lib/vibsync_ros/NAME, with the
    prefix from the ament index (get_package_prefix); pip put the console scripts in bin/ only."""
    pytest.importorskip("ament_index_python")
    prefix = request.getfixturevalue(install)
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    env.update(AMENT_PREFIX_PATH=str(prefix),
               PYTHONPATH=str(Path(sysconfig.get_path("purelib", vars={"base": str(prefix)}))))
    result = subprocess.run([sys.executable, "-c", ROS2RUN_RESOLUTION, PACKAGE], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    found_prefix, executables = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(found_prefix) == prefix
    assert [Path(e).name for e in executables] == sorted(_console_scripts())
    twin = prefix / "lib" / PACKAGE / "conveyor_twin"
    result = subprocess.run([str(twin), "--help"], cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert "exit codes" in result.stdout


# --- README and CI --------------------------------------------------------------------------

def _quick_start_commands() -> list[str]:
    """The commands of the README's first shell block (comment lines aside)."""
    block = re.search(r"```sh\n(.*?)```", (REPO / "README.md").read_text(), re.S)
    assert block, "README.md has no ```sh block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_readme_has_exactly_two_fresh_machine_commands():
    start, tests = _quick_start_commands()
    assert start.endswith(".venv/bin/conveyor_twin")
    assert "pytest" in tests
    set_up = "python3 -m venv .venv && .venv/bin/pip install -e '.[ros,test]'"
    assert start.startswith(set_up) and tests.startswith(set_up)


def test_ci_runs_the_readme_test_command_literally():
    _, tests = _quick_start_commands()
    assert tests in (REPO / ".ci" / "run").read_text(), f".ci/run does not run the README's test command:\n{tests}"
