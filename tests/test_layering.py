"""The packages form layers without a cycle, and each package.xml declares exactly what the
package imports (module imports found in its sources, plus the message packages the contract
names in its topic types)."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WS_SRC = REPO / "ros_ws" / "src"
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "sensor_msgs",
                "rosgraph_msgs", "diagnostic_msgs", "ament_index_python"}
#: Python module -> rosdep key, for the third-party modules the packages import
#: (a "-pip" key: the package comes from PyPI, pinned in requirements.txt).
THIRD_PARTY = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib", "jsonschema": "python3-jsonschema",
    "pytest": "python3-pytest", "pandas": "python3-pandas",
    "andes": "python3-andes-pip", "cvxpy": "python3-cvxpy-pip", "control": "python3-control-pip",
    "slycot": "python3-slycot-pip", "clarabel": "python3-clarabel-pip", "scs": "python3-scs-pip",
    "threadpoolctl": "python3-threadpoolctl-pip", "ocpp": "python3-ocpp-pip",
    "rosbags": "python3-rosbags-pip", "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip", "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets-pip", "hypothesis": "python3-hypothesis",
    "openpyxl": "python3-openpyxl", "zstandard": "python3-zstandard", "PIL": "python3-pil",
    "psutil": "python3-psutil", "setproctitle": "python3-setproctitle",
    "kvxopt": "python3-kvxopt-pip",
    "cryptography": "python3-cryptography", "uvloop": "python3-uvloop",
    "distributed": "python3-distributed-pip", "numba": "python3-numba-pip",
}
#: Test helper modules (imported by name from a test folder's sys.path).
TEST_HELPERS = {p.stem for d in ("test", "tests") for p in REPO.glob(f"*/{d}/*.py")}
#: Packages the launcher starts by module name (``python -m evshield.noderun PKG.node``, and the
#: charging stations of a websocket run, ``python -m evcs_sim``).
LAUNCHED = {"grid_sim_node", "observer_node", "defender_node", "cms_ocpp_bridge", "attacker_node",
            "evcs_sim"}


def workspace_packages() -> dict[str, Path]:
    """{name: folder} of every package linked into ``ros_ws/src``."""
    return {p.name: p.resolve() for p in sorted(WS_SRC.iterdir()) if (p / "package.xml").exists()}


def declared(folder: Path) -> tuple[set[str], set[str]]:
    """(exec/build dependencies, test dependencies) of a package.xml."""
    root = ET.parse(folder / "package.xml").getroot()
    run = {e.text.strip() for tag in ("depend", "exec_depend", "build_depend")
           for e in root.findall(tag)}
    test = {e.text.strip() for e in root.findall("test_depend")}
    return run, test


def imported(files: list[Path], own: str, workspace: set[str]) -> set[str]:
    """Dependency keys of the non-stdlib top-level modules ``files`` import (any scope)."""
    keys: set[str] = set()
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for top in {n.split(".")[0] for n in names}:
                if top == own or top in sys.stdlib_module_names or top in TEST_HELPERS:
                    continue
                if top in workspace or top in ROS_PACKAGES:
                    keys.add(top)
                elif top in THIRD_PARTY:
                    keys.add(THIRD_PARTY[top])
                else:
                    keys.add(f"unmapped module {top!r}")
    return keys


def sources(folder: Path, tests: bool) -> list[Path]:
    files = [p for p in folder.rglob("*.py") if "build" not in p.parts and ".egg-info" not in str(p)]
    in_tests = lambda p: bool({"test", "tests"} & set(p.relative_to(folder).parts))  # noqa: E731
    return [p for p in files if in_tests(p) == tests and p.name != "setup.py"]


def contract_message_packages() -> set[str]:
    from evshield_base import contract
    return {t.msg_type.split("/")[0] for t in contract.TOPICS}


PACKAGES = workspace_packages()


def test_every_package_of_the_repo_is_in_the_workspace():
    expected = {"offline_synthesis", "evshield_base", "grid_sim_node", "observer_node",
                "defender_node", "cms_ocpp_bridge", "evcs_sim", "attacker_node", "evshield"}
    assert expected <= set(PACKAGES), sorted(expected - set(PACKAGES))


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_package_xml_declares_exactly_what_the_package_imports(name):
    folder = PACKAGES[name]
    run, test = declared(folder)
    uses = imported(sources(folder, tests=False), name, set(PACKAGES))
    if name == "evshield_base":
        uses |= contract_message_packages()          # msg_class() imports them by type name
    if name == "evshield":
        uses |= LAUNCHED                              # started as processes, by module name
    assert not {k for k in uses if k.startswith("unmapped")}, uses
    assert run == uses, (f"{name}/package.xml: missing {sorted(uses - run)}, "
                         f"not imported {sorted(run - uses)}")
    test_uses = imported(sources(folder, tests=True), name, set(PACKAGES)) - run
    assert test <= test_uses | {"python3-pytest"} and test_uses <= test, (
        f"{name}/package.xml test_depend: missing {sorted(test_uses - test)}, "
        f"not imported {sorted(test - test_uses)}")


def test_layers_have_no_cycle_and_the_nodes_sit_between_base_and_tools():
    graph = {n: declared(f)[0] & set(PACKAGES) for n, f in PACKAGES.items()}
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as exc:                                    # pragma: no cover - the failure
        pytest.fail(f"dependency cycle: {exc.args[1]}")
    nodes = {"grid_sim_node", "observer_node", "defender_node", "cms_ocpp_bridge", "attacker_node"}
    assert order.index("offline_synthesis") < order.index("evshield_base")
    assert all(order.index("evshield_base") < order.index(n) < order.index("evshield") for n in nodes)
    assert graph["offline_synthesis"] == set()                   # pure numerics: no ROS package
    for n in nodes:
        assert "evshield" not in graph[n], f"{n} depends on the tool package"
    # the charging stations are the CMS bridge's peers: on top of it, under the tools, no ROS
    assert order.index("cms_ocpp_bridge") < order.index("evcs_sim") < order.index("evshield")
    assert "rclpy" not in graph["evcs_sim"] and "rclpy" not in declared(PACKAGES["evcs_sim"])[0]
