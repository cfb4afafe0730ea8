"""Layers point one way (docs/architecture.md, "Layers"): no package under src/ imports one it must not.

Every .py under src/ is parsed (ast, nothing is imported), and every import in it, at the top or
inside a function, is checked against LAYERS. So is each package.xml's affine_nh_* dependencies.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

#: stands for rclpy, rosidl, ament and every ROS interface package (*_msgs, *_srvs, *_interfaces)
ROS = "ROS"
#: package -> what it may import besides itself, the standard library and non-ROS third-party
#: packages (numpy, mcap, mcap_ros2, ...). A package under src/ that is missing here fails the test;
#: a package listed here is checked only when its directory exists.
LAYERS: dict[str, frozenset[str]] = {
    "affine_nh_core": frozenset(),                                    # plain Python, the bottom
    "affine_nh_ros": frozenset({"affine_nh_core", "affine_nh_msgs", ROS}),
    "affine_nh_sim": frozenset({"affine_nh_ros", "affine_nh_core", "affine_nh_msgs", ROS}),
    "affine_nh_controller": frozenset({"affine_nh_ros", "affine_nh_core", "affine_nh_msgs", ROS}),
    "affine_nh_bag": frozenset({"affine_nh_core"}),                   # the bag library: no rclpy, no ROS
    "affine_nh_bag_nodes": frozenset({"affine_nh_bag", "affine_nh_ros", "affine_nh_core", "affine_nh_msgs", ROS}),
    "affine_nh_offline": frozenset({"affine_nh_bag", "affine_nh_core"}),   # the offline CLI, ROS-free
    # the composed suite (one process): above sim and controller, which it puts on one executor
    "affine_nh_bringup": frozenset({"affine_nh_sim", "affine_nh_controller", "affine_nh_ros", "affine_nh_core",
                                    "affine_nh_msgs", ROS}),
    "affine_nh_msgs": frozenset({ROS}),                               # rosidl only, no Python of its own
}
#: package.xml dependencies allowed without an import: a package whose executables it starts, or
#: whose files it reads (the .msg definitions that every bag carries)
USES_WITHOUT_IMPORT: dict[str, frozenset[str]] = {
    "affine_nh_bag": frozenset({"affine_nh_msgs"}),                    # the .msg files every bag carries
    "affine_nh_bag_nodes": frozenset({"affine_nh_controller"}),        # replay --controller starts controller_node
    "affine_nh_offline": frozenset({"affine_nh_msgs"}),
}
_ROS_MODULE = re.compile(r"^(rclpy|rosidl\w*|rcl\w*|rmw\w*|ament_\w+|launch\w*|ros2\w*|\w+_(msgs|srvs|interfaces))$")


@dataclass(frozen=True)
class Violation:
    file: str          # relative to src/
    line: int
    package: str       # the importing package
    imported: str      # the imported top-level module

    def __str__(self) -> str:
        return f"src/{self.file}:{self.line}: {self.package} imports {self.imported}, which it must not"


def layer_of(module: str) -> str | None:
    """What a top-level module is for LAYERS: an affine_nh_* package, ROS, or None (stdlib, third party)."""
    if module.startswith("affine_nh_"):
        return module
    return ROS if _ROS_MODULE.match(module) else None


def rule_for(package: str, src: Path = SRC) -> frozenset[str]:
    """The imports `package` may make."""
    return LAYERS[package]


def imported_modules(source: str, filename: str = "<source>") -> list[tuple[int, str]]:
    """(line, top-level module) of every absolute import in `source`, nested ones included."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name.split(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module.split(".")[0]))
    return found


def check_source(package: str, source: str, file: str = "<source>", src: Path = SRC) -> list[Violation]:
    """The imports of one file of `package` that its rule forbids."""
    allowed = rule_for(package, src) | {package}
    return [Violation(file, line, package, module) for line, module in imported_modules(source, file)
            if layer_of(module) is not None and layer_of(module) not in allowed]


def packages(src: Path = SRC) -> list[str]:
    return sorted(p.name for p in src.iterdir() if p.is_dir() and (p / "package.xml").is_file())


def find_violations(src: Path = SRC) -> list[Violation]:
    """Every forbidden import in every .py file under `src` (a package without a rule is an error)."""
    unknown = [p for p in packages(src) if p not in LAYERS]
    assert not unknown, f"no import rule for {', '.join(unknown)}: add it to LAYERS in {Path(__file__).name}"
    violations = []
    for package in packages(src):
        for path in sorted((src / package).rglob("*.py")):
            file = path.relative_to(src).as_posix()
            violations += check_source(package, path.read_text(), file, src)
    return violations


def find_dependency_violations(src: Path = SRC) -> list[str]:
    """package.xml dependencies on affine_nh_* packages that the import rule does not allow."""
    found = []
    for package in packages(src):
        allowed = rule_for(package, src) | USES_WITHOUT_IMPORT.get(package, frozenset())
        try:
            root = ET.parse(src / package / "package.xml").getroot()
        except ET.ParseError as exc:   # e.g. '--' inside a comment: colcon then leaves the package out
            found.append(f"src/{package}/package.xml: not well-formed XML ({exc})")
            continue
        for element in root:
            if element.tag.endswith("depend") and (element.text or "").startswith("affine_nh_") \
                    and element.text not in allowed:
                found.append(f"src/{package}/package.xml: <{element.tag}>{element.text}</{element.tag}>, "
                             f"which {package} must not depend on")
    return found


def test_no_package_imports_one_it_must_not():
    unexpected = find_violations()
    assert not unexpected, "imports against the layers (docs/architecture.md, Layers):\n" + "\n".join(
        map(str, unexpected))


def test_package_xml_dependencies_follow_the_layers():
    found = find_dependency_violations()
    assert not found, "\n".join(found)


def test_sim_and_controller_do_not_depend_on_each_other():
    for package, other in (("affine_nh_sim", "affine_nh_controller"), ("affine_nh_controller", "affine_nh_sim")):
        text = (SRC / package / "package.xml").read_text()
        assert "affine_nh_ros" in text and other not in text, package


# -- the checker catches what it must (synthetic sources and trees) -------------------------------
@pytest.mark.parametrize("package, source, imported", [
    ("affine_nh_core", "import rclpy\n", "rclpy"),
    ("affine_nh_core", "def f():\n    from geometry_msgs.msg import Pose\n", "geometry_msgs"),
    ("affine_nh_core", "from affine_nh_ros.topics import STATE_TOPIC\n", "affine_nh_ros"),
    ("affine_nh_ros", "from affine_nh_sim.plant_node import PlantNode\n", "affine_nh_sim"),
    ("affine_nh_sim", "import affine_nh_controller.controller_node\n", "affine_nh_controller"),
    ("affine_nh_controller", "from affine_nh_sim import plant_node\n", "affine_nh_sim"),
    ("affine_nh_controller", "from affine_nh_bag.bagfile import BagReader\n", "affine_nh_bag"),
    ("affine_nh_offline", "from rosidl_runtime_py import message_to_ordereddict\n", "rosidl_runtime_py"),
])
def test_a_forbidden_import_is_caught(package, source, imported):
    violations = check_source(package, source, "synthetic.py")
    assert [(v.package, v.imported, v.line) for v in violations] == [
        (package, imported, source.count("\n", 0, source.index(imported)) + 1)]
    assert f"synthetic.py:{violations[0].line}: {package} imports {imported}" in str(violations[0])


@pytest.mark.parametrize("package, source", [
    ("affine_nh_core", "import numpy\nfrom . import model\nfrom .errors import ConfigError\nimport affine_nh_core.plant\n"),
    ("affine_nh_ros", "import rclpy\nfrom rclpy.qos import QoSProfile\nfrom affine_nh_core.errors import X\n"
                      "from affine_nh_msgs.msg import ConstrainedState\nfrom nav_msgs.msg import Odometry\n"),
    ("affine_nh_sim", "from affine_nh_ros.topics import DATA_QOS\nimport pymavlink\n"),
    ("affine_nh_bag_nodes", "from affine_nh_bag.bagfile import BagWriter\nfrom affine_nh_ros.topics import X\n"),
    ("affine_nh_offline", "from affine_nh_bag.offline import write_timeseries_bag\nimport mcap_ros2\n"),
])
def test_an_allowed_import_passes(package, source):
    assert check_source(package, source) == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_the_bag_library_must_not_import_rclpy(tmp_path):
    files = {"affine_nh_bag/package.xml": "<package><name>affine_nh_bag</name></package>",
             "affine_nh_bag/affine_nh_bag/recorder_node.py": "import rclpy\n"}
    assert [str(v) for v in find_violations(_tree(tmp_path, files))] == [
        "src/affine_nh_bag/affine_nh_bag/recorder_node.py:1: affine_nh_bag imports rclpy, which it must not"]


def test_a_tree_with_violations_and_an_unknown_package(tmp_path):
    src = _tree(tmp_path, {
        "affine_nh_core/package.xml": "<package><depend>affine_nh_ros</depend></package>",
        "affine_nh_core/affine_nh_core/a.py": "import os\n\ndef f():\n    import affine_nh_sim\n",
        "affine_nh_sim/package.xml": "<package><exec_depend>affine_nh_controller</exec_depend></package>",
        "affine_nh_sim/affine_nh_sim/b.py": "from affine_nh_controller.parameters import ConfigParameters\n"})
    assert [str(v) for v in find_violations(src)] == [
        "src/affine_nh_core/affine_nh_core/a.py:4: affine_nh_core imports affine_nh_sim, which it must not",
        "src/affine_nh_sim/affine_nh_sim/b.py:1: affine_nh_sim imports affine_nh_controller, which it must not"]
    assert find_dependency_violations(src) == [
        "src/affine_nh_core/package.xml: <depend>affine_nh_ros</depend>, which affine_nh_core must not depend on",
        "src/affine_nh_sim/package.xml: <exec_depend>affine_nh_controller</exec_depend>, "
        "which affine_nh_sim must not depend on"]
    (src / "affine_nh_sim" / "package.xml").write_text("<package><depend>affine_nh_ros</depend>  <!-- --set --></package>")
    assert find_dependency_violations(src)[1].startswith(
        "src/affine_nh_sim/package.xml: not well-formed XML (not well-formed (invalid token): line 1")
    _tree(tmp_path, {"affine_nh_viewer/package.xml": "<package/>"})
    with pytest.raises(AssertionError, match="no import rule for affine_nh_viewer"):
        find_violations(src)
