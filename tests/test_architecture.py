"""The layers of docs/architecture.md, read from the code: package.xml files declare exactly what
each package's modules import, no import circle between modules or packages, the ROS-free
layers import no rclpy (directly or through another module), and nothing depends on el_bringup."""
import ast
import functools
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import networkx as nx
import pytest

from conftest import ROOT

SRC = ROOT / "ros_ws" / "src"
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").exists())

# Python modules that are ROS packages themselves keep their name; the others are rosdep keys.
ROS_MODULES = {"rclpy", "ament_index_python", "sensor_msgs", "std_msgs", "std_srvs", "diagnostic_msgs", "rosgraph_msgs",
               "visualization_msgs", "geometry_msgs",
               "builtin_interfaces", "rcl_interfaces"}
PYTHON_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "networkx": "python3-networkx",
               "matplotlib": "python3-matplotlib", "mcap": "python3-mcap", "mcap_ros2": "python3-mcap-ros2-support",
               "zstandard": "python3-zstandard", "pytest": "python3-pytest",
               "tqdm": "python3-tqdm", "foxglove": "python3-foxglove-sdk-pip", "pinocchio": "pinocchio",
               "example-robot-data": "example-robot-data", "mujoco": "python3-mujoco-pip", "pyarrow": "python3-pyarrow", "distributed": "python3-distributed",
               "optuna": "python3-optuna"}
# Distributions a package reads files of (importlib.metadata.distribution("NAME")), not imports.
DATA_DISTRIBUTION = re.compile(r'metadata\.distribution\("([A-Za-z0-9_.-]+)"\)')
# The bottom layers and the analysis: installing any of them must not install ROS.
ROS_FREE = ("el_core", "el_bag", "el_experiment", "el_analysis")


def _modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for the package's Python package (setup.py excluded)."""
    base = SRC / package
    out = {}
    for path in sorted((base / package).rglob("*.py")):
        rel = path.relative_to(base).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = path
    return out


ALL_MODULES = {name: path for pkg in PACKAGES for name, path in _modules(pkg).items()}


@functools.cache
def _imports(path: Path) -> frozenset[str]:
    """Every module an import statement of the file names (at any depth, relative ones resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}: relative import; the project uses absolute imports")
            found.add(node.module)
            # 'from el_msgs_shim import conventions' imports the module el_msgs_shim.conventions.
            found.update(f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in ALL_MODULES)
    return frozenset(found)


def _launched(path: Path) -> set[str]:
    """Project modules the file names in a string: the launcher runs them as ``python -m``."""
    tree = ast.parse(path.read_text(), str(path))
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and "." in n.value and n.value in ALL_MODULES}


def _top(name: str) -> str:
    return name.split(".")[0]


def _dependency_key(module: str) -> str | None:
    top = _top(module)
    if top in sys.stdlib_module_names or top == "__future__":
        return None
    if top in PACKAGES or top in ROS_MODULES:
        return top
    if top in PYTHON_KEYS:
        return PYTHON_KEYS[top]
    raise AssertionError(f"import of {module!r}: no package key known for it (add it to the table in this test)")


def _declared(package: str) -> tuple[set[str], set[str]]:
    root = ET.parse(SRC / package / "package.xml").getroot()
    run = {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag)}
    test = {e.text.strip() for e in root.iter("test_depend")}
    return run, test


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_exactly_what_the_code_imports(package):
    imported = set()
    for path in _modules(package).values():
        used = _imports(path) | _launched(path) | set(DATA_DISTRIBUTION.findall(path.read_text()))
        imported.update(k for k in map(_dependency_key, used) if k and k != package)
    run, test = _declared(package)
    assert sorted(run - imported) == [], f"{package}/package.xml declares exec_depend it does not import"
    assert sorted(imported - run) == [], f"{package} imports packages its package.xml does not declare"
    # Its own tests (test/, what colcon test runs) may import more: those are its test_depend.
    tested = set()
    for path in sorted((SRC / package / "test").glob("*.py")):
        tested.update(k for k in map(_dependency_key, _imports(path)) if k and k != package)
    assert "python3-pytest" in tested, f"{package} has no test of its own for colcon test"
    assert test == tested - run, f"{package}/package.xml: test_depend is not what its test/ imports"


@functools.cache
def _module_graph() -> nx.DiGraph:
    g = nx.DiGraph()
    for name, path in ALL_MODULES.items():
        g.add_node(name)
        for imp in _imports(path):
            if imp in ALL_MODULES and imp != name:
                g.add_edge(name, imp)
    return g


def test_no_import_circle_between_modules():
    cycles = list(nx.simple_cycles(_module_graph()))
    assert cycles == []


def test_no_dependency_circle_between_packages_and_nothing_depends_on_el_bringup():
    g = nx.DiGraph()
    for pkg in PACKAGES:
        g.add_node(pkg)
        run, _ = _declared(pkg)
        g.add_edges_from((pkg, d) for d in run if d in PACKAGES)
    assert list(nx.simple_cycles(g)) == []
    assert list(g.predecessors("el_bringup")) == []
    # The layers: el_core at the bottom, el_experiment on it, el_analysis above both.
    assert "el_core" in g.successors("el_experiment") and "el_experiment" in g.successors("el_analysis")
    assert nx.descendants(g, "el_core") == set()
    assert not ({"el_bringup", "el_analysis", "el_recorder"} & set(nx.descendants(g, "el_experiment")))


@pytest.mark.parametrize("package", ROS_FREE)
def test_ros_free_packages_depend_on_nothing_that_brings_ros(package):
    """Every package.xml dependency, followed through the project's packages, is no ROS package."""
    reach, todo = set(), [package]
    while todo:
        run, _ = _declared(todo.pop())
        todo += [d for d in run if d in PACKAGES and d not in reach]
        reach |= run
    assert sorted(d for d in reach if d in ROS_MODULES or d.endswith("_msgs") or d == "el_msgs_shim") == []


def _reaches_ros(module: str, g: nx.DiGraph) -> list[str]:
    """External ROS modules imported by ``module`` or by any project module it imports."""
    reach = {module} | nx.descendants(g, module)
    out = []
    for name in sorted(reach):
        out += [f"{name} imports {imp}" for imp in sorted(_imports(ALL_MODULES[name]))
                if _top(imp) in ROS_MODULES]
    return out


@pytest.mark.parametrize("module", [m for m in ALL_MODULES if _top(m) in ROS_FREE])
def test_ros_free_layers_import_no_ros(module):
    assert _reaches_ros(module, _module_graph()) == []


def test_imports_are_at_the_top_of_modules():
    """Imports inside functions can hide an import circle; the ones allowed are named and say why."""
    # The report draws figures only when asked; pinocchio (0.2 s and ~50 MB per process) loads only
    # for a URDF model, so the two-link arm's runs never pay for it; MuJoCo only for an agent on it;
    # pyarrow (Parquet), Dask and optuna only for the commands that write Parquet, sweep or search.
    allowed = {("el_analysis.report", "el_analysis.figures"), ("el_analysis.report", "el_analysis.study_figures"), ("el_core.models.urdf", "pinocchio"),
               ("el_core.mujoco_plant", "mujoco"), ("el_analysis.export", "pyarrow"),
               ("el_analysis.export", "pyarrow.parquet"), ("el_experiment.sweep", "distributed"),
               ("el_experiment.sweep", "pyarrow.csv"), ("el_experiment.sweep", "pyarrow.parquet"),
               ("el_bringup.benchmarks.sweep", "distributed"), ("el_experiment.search", "optuna")}
    nested = []
    for name, path in ALL_MODULES.items():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for inner in ast.walk(node):
                    if isinstance(inner, (ast.Import, ast.ImportFrom)):
                        mod = inner.module if isinstance(inner, ast.ImportFrom) else inner.names[0].name
                        if (name, mod) not in allowed:
                            nested.append(f"{name}: import of {mod} inside {node.name}()")
    assert nested == []


def test_tests_import_no_private_name():
    private = []
    for path in sorted((ROOT / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and _top(node.module) in PACKAGES:
                private += [f"{path.name}: {node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
    assert private == []


# A run directory's names (el_experiment.run_dir): what no other module may join onto a path.
RUN_DIR_NAMES = {"run.json", "metrics.json", "events.jsonl", "timeline.json", "network.json", "foxglove-layout.json",
                 "samples", "reports", "logs", "params", "status", "report", "bag", "leader.start", "watch.progress",
                 "watch.graph", "watch.clock", "run-file.json", "samples.npz", "scenario.yaml"}
RUN_DIR_SUFFIXES = (".journal", ".progress", ".gains.jsonl", ".npz")


def _literal_text(node: ast.expr) -> str | None:
    """The text of a string literal, or the constant parts of an f-string, else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value for v in node.values if isinstance(v, ast.Constant) and isinstance(v.value, str))
    return None


def test_only_the_run_directory_type_knows_a_run_directorys_names():
    """el_experiment.run_dir.RunDir alone joins a run directory's file and folder names onto a
    path: every other module (the nodes get their paths as parameters) asks it."""
    found = []
    for name, path in ALL_MODULES.items():
        if name == "el_experiment.run_dir":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
                text = _literal_text(node.right)
                if text is not None and (text in RUN_DIR_NAMES or text.endswith(RUN_DIR_SUFFIXES)):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: / {text!r}")
    assert not found, "\n".join(found)
