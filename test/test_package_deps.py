"""Every ROS package a package's Python code imports is declared in its package.xml, and the
cube_sorter packages depend one way: interfaces <- robot <- vision <- planner.

For each package under src/ (a package.xml, Python sources under src/<pkg>/<pkg>/) the
top-level modules of every ``import`` and ``from ... import`` (``ast``, imports inside functions
too; relative imports are the package's own) are kept when they are ROS packages: the packages
under src/ and those of the ament index of the venv, of install/ and of AMENT_PREFIX_PATH. Each
must be an ``exec_depend`` or ``depend`` of the importing package: a Python import happens at
run time, so a ``build_depend`` alone does not count. Message and service files (msg/, srv/)
count too: a field ``geometry_msgs/Pose pose`` needs geometry_msgs as a ``depend``. The
cube_sorter imports (and package.xml dependencies) must go down the layering only, which also
rules out a cycle; the cycle check stands on its own so that a new package outside the
layering is still checked. The checker is tested itself on a copy of src/ with bad imports.
"""
from __future__ import annotations

import ast
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Lowest first: a package may import only packages before it.
LAYERS = ("cube_sorter_interfaces", "cube_sorter_robot", "cube_sorter_vision", "cube_sorter_planner")
RUN_DEPENDS = ("depend", "exec_depend")


def source_packages(root: Path) -> dict[str, Path]:
    """{name: folder} of the packages under ``root``/src (their package.xml's name)."""
    out = {}
    for xml in sorted((root / "src").glob("*/package.xml")):
        name = ET.parse(xml).getroot().findtext("name", "").strip()
        out[name] = xml.parent
    return out


def ament_packages(root: Path) -> set[str]:
    """The packages of the ament indexes of the venv, install/ (merged or isolated) and
    AMENT_PREFIX_PATH."""
    prefixes = [root / ".venv", root / "install", *sorted((root / "install").glob("*"))]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    names = set()
    for prefix in prefixes:
        index = prefix / "share" / "ament_index" / "resource_index" / "packages"
        if index.is_dir():
            names |= {p.name for p in index.iterdir()}
    return names


def declared(package_dir: Path) -> dict[str, set[str]]:
    """{tag: names} of the dependency tags of a package.xml."""
    out: dict[str, set[str]] = {}
    for el in ET.parse(package_dir / "package.xml").getroot():
        if el.tag.endswith("depend") and el.text:
            out.setdefault(el.tag, set()).add(el.text.strip())
    return out


def python_imports(package_dir: Path, name: str) -> dict[str, list[str]]:
    """{top-level module: ["file:line", ...]} of the package's Python sources."""
    out: dict[str, list[str]] = {}
    for path in sorted((package_dir / name).rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:   # removed since the listing (a file being renamed)
            continue
        tree = ast.parse(text, str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules = [node.module]
            else:
                continue
            for module in modules:
                where = f"{path.relative_to(package_dir.parent.parent)}:{node.lineno}"
                out.setdefault(module.split(".")[0], []).append(where)
    return out


def interface_imports(package_dir: Path) -> dict[str, list[str]]:
    """{package: ["file:line", ...]} of the field types ``pkg/Type`` of msg/ and srv/ files."""
    out: dict[str, list[str]] = {}
    for path in sorted([*package_dir.glob("msg/*.msg"), *package_dir.glob("srv/*.srv")]):
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            words = line.split("#", 1)[0].split()
            if words and "/" in words[0]:
                where = f"{path.relative_to(package_dir.parent.parent)}:{lineno}"
                out.setdefault(words[0].split("/")[0], []).append(where)
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` as [a, b, ..., a], or None."""
    state: dict[str, int] = {}   # 1 on the path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def dependency_problems(root: Path) -> list[str]:
    """What is wrong with the packages under ``root``/src, one sentence each ([] = nothing)."""
    packages = source_packages(root)
    ros = ament_packages(root) | set(packages)
    problems = []
    graph: dict[str, set[str]] = {name: set() for name in packages}
    for name, folder in packages.items():
        tags = declared(folder)
        run = set().union(*(tags.get(t, set()) for t in RUN_DEPENDS))
        build_only = tags.get("build_depend", set()) - run
        uses = {m: w for m, w in python_imports(folder, name).items() if m in ros and m != name}
        for module, where in interface_imports(folder).items():
            if module != name:
                uses.setdefault(module, []).extend(where)
        for module, where in sorted(uses.items()):
            if module.startswith("cube_sorter_"):
                graph[name].add(module)
            if module in run:
                continue
            how = "only as a build_depend (an import needs exec_depend or depend)" if module in build_only \
                else "not at all"
            problems.append(f"{name} imports the ROS package {module} ({', '.join(where[:3])}"
                            f"{', ...' if len(where) > 3 else ''}) but its package.xml declares it {how}")
        for dep in sorted(run | tags.get("build_depend", set())):
            if dep.startswith("cube_sorter_") and dep != name:
                graph[name].add(dep)
    for name in sorted(graph):
        if name.startswith("cube_sorter_") and name not in LAYERS:
            problems.append(f"{name} is in no layer of {LAYERS}: place it in test_package_deps.LAYERS")
            continue
        for dep in sorted(graph[name]):
            if name in LAYERS and dep in LAYERS and LAYERS.index(dep) >= LAYERS.index(name):
                problems.append(f"{name} depends on {dep}, which is not below it "
                                f"(layers, lowest first: {' <- '.join(LAYERS)})")
    cycle = find_cycle(graph)
    if cycle:
        problems.append("the cube_sorter packages depend in a cycle: " + " -> ".join(cycle))
    return problems


def test_every_ros_import_is_declared_and_packages_depend_one_way():
    problems = dependency_problems(ROOT)
    assert not problems, "\n".join(problems)


def test_the_checker_finds_what_it_is_for():
    # the real tree has the packages the check expects, and the index answers
    packages = source_packages(ROOT)
    assert set(LAYERS) <= set(packages), f"src/ holds {sorted(packages)}"
    assert {"rclpy", "geometry_msgs", "std_msgs"} <= ament_packages(ROOT)
    imports = python_imports(packages["cube_sorter_robot"], "cube_sorter_robot")
    assert "rclpy" in imports and "cube_sorter_interfaces" in imports
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_checker_fails_on_a_copy_with_bad_imports(tmp_path):
    shutil.copytree(ROOT / "src", tmp_path / "src", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for prefix in (".venv", "install"):   # the same ament index as the real tree
        if (ROOT / prefix).exists():
            (tmp_path / prefix).symlink_to(ROOT / prefix)
    assert dependency_problems(tmp_path) == dependency_problems(ROOT)
    robot = tmp_path / "src" / "cube_sorter_robot"
    run = set().union(*(declared(robot).get(t, set()) for t in RUN_DEPENDS))
    undeclared = sorted(p for p in ament_packages(ROOT) if p.endswith("_msgs") and p not in run)[0]
    target = robot / "cube_sorter_robot" / "trajectory.py"
    target.write_text(target.read_text() + (
        "\n\ndef _late():\n"
        f"    from {undeclared}.msg import Header\n"
        "    import cube_sorter_planner.planning\n"
        "    return Header, cube_sorter_planner\n"))
    problems = dependency_problems(tmp_path)
    text = "\n".join(problems)
    assert any(f"cube_sorter_robot imports the ROS package {undeclared}" in p
               and "cube_sorter_robot/trajectory.py:" in p for p in problems), text
    assert any("cube_sorter_robot imports the ROS package cube_sorter_planner" in p for p in problems), text
    assert any("cube_sorter_robot depends on cube_sorter_planner, which is not below it" in p
               for p in problems), text
    assert any("cycle" in p and "cube_sorter_planner" in p and "cube_sorter_robot" in p for p in problems), text
    # declaring it as build_depend only is still an error, worded as such
    xml = robot / "package.xml"
    xml.write_text(xml.read_text().replace("<export>", f"<build_depend>{undeclared}</build_depend>\n  <export>"))
    assert any(f"{undeclared}" in p and "only as a build_depend" in p for p in dependency_problems(tmp_path))
