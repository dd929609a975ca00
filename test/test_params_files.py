"""config/params/<node>.yaml: standard ROS 2 params files naming only what each node declares.

The declarations are read from the node sources with ``ast`` (no import, no rclpy): every
``declare_parameter("name", default, ...)``; the loop form planner_node uses,
``for name, (default, ...) in TABLE.items(): self.declare_parameter(name, default, ...)`` over
a module-level dict literal; and a helper method that passes its arguments on
(``def _declare(self, name, default, ...)``, called with literals, also through
``p = self._declare``), or node_main's ``declare_read_only(self, name, default, ...)`` (also
through ``p = functools.partial(declare_read_only, self)``). A default that is a call counts as a ``str`` when the function
(module-level, or imported from a module under src/) is annotated ``-> str``. Each file must
parse, name only declared parameters, give each the type of its default (rclpy refuses an
INTEGER for a DOUBLE parameter, so 1 for 1.0 stops the node) and carry a comment per
parameter. The last test loads every file through rcl itself, as ``--params-file`` does.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PARAMS_DIR = ROOT / "config" / "params"
NODES = ("robot_node", "camera_node", "marker_detector_node", "planner_node", "coordinator_node",
         "twin_world_node")
#: Parameters every rclpy node declares itself (name: type of the value).
RCLPY_PARAMETERS = {"use_sim_time": bool}
#: Node parameters sort_cubes.sh may still set with -p although a params file sets them: its
#: --realtime and --viewer options, and --twin's backend, tty_dev and time_scale (with --realtime).
SCRIPT_OPTIONS = {"real_time_factor", "viewer", "backend", "tty_dev", "time_scale"}


class Unknown:
    """The default of a declaration whose type the sources do not tell."""

    def __init__(self, why: str):
        self.why = why


def node_source(node: str) -> Path:
    found = sorted(ROOT.glob(f"src/*/cube_sorter_*/{node}.py"))
    assert len(found) == 1, f"{node}: expected one source src/*/cube_sorter_*/{node}.py, found {found}"
    return found[0]


def _module_file(module: str | None, level: int, here: Path) -> Path | None:
    """The file under src/ of ``from <level dots><module> import ...`` written in ``here``."""
    if level:
        base = here.parent
        for _ in range(level - 1):
            base = base.parent
        parts = module.split(".") if module else []
    else:
        if not module:
            return None
        first, *parts = module.split(".")
        base = ROOT / "src" / first / first
    path = base.joinpath(*parts)
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _returns_str(tree: ast.Module, path: Path, func: ast.expr, depth: int = 0) -> bool:
    """Whether ``func`` (a Name or module.Attribute) is a function annotated ``-> str``."""
    if depth > 3:
        return False
    if isinstance(func, ast.Name):
        for stmt in tree.body:
            if isinstance(stmt, ast.FunctionDef) and stmt.name == func.id:
                r = stmt.returns
                return (isinstance(r, ast.Name) and r.id == "str") or \
                       (isinstance(r, ast.Constant) and r.value == "str")
        for stmt in ast.walk(tree):
            if isinstance(stmt, ast.ImportFrom):
                for alias in stmt.names:
                    if (alias.asname or alias.name) == func.id:
                        target = _module_file(stmt.module, stmt.level, path)
                        if target is not None:
                            other = ast.parse(target.read_text(), str(target))
                            return _returns_str(other, target, ast.Name(id=alias.name), depth + 1)
        return False
    if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name):
        for stmt in ast.walk(tree):
            if isinstance(stmt, ast.ImportFrom):
                for alias in stmt.names:
                    if (alias.asname or alias.name) == func.value.id:
                        sub = f"{stmt.module}.{alias.name}" if stmt.module else alias.name
                        target = _module_file(sub, stmt.level, path)
                        if target is not None:
                            other = ast.parse(target.read_text(), str(target))
                            return _returns_str(other, target, ast.Name(id=func.attr), depth + 1)
    return False


def _default_value(tree: ast.Module, path: Path, node: ast.expr):
    try:
        return ast.literal_eval(node)
    except ValueError:
        pass
    if isinstance(node, ast.JoinedStr):
        return ""
    if isinstance(node, ast.Call) and _returns_str(tree, path, node.func):
        return ""
    return Unknown(f"default {ast.unparse(node)!r} is neither a literal nor a call of a "
                   "function annotated '-> str'")


def _arg(call: ast.Call, index: int, keyword: str) -> ast.expr | None:
    """Argument ``index`` of ``call``, positional or by ``keyword``."""
    if len(call.args) > index and not any(isinstance(a, ast.Starred) for a in call.args[:index + 1]):
        return call.args[index]
    return next((k.value for k in call.keywords if k.arg == keyword), None)


def _enclosing(parents: dict, node: ast.AST, kind) -> ast.AST | None:
    node = parents.get(node)
    while node is not None and not isinstance(node, kind):
        node = parents.get(node)
    return node


def _loop_declarations(tree: ast.Module, path: Path, loop: ast.For, name_arg: ast.Name,
                       default_arg: ast.expr | None, where: str) -> dict:
    """``for name, (default, ...) in TABLE.items(): ...declare_parameter(name, default)``."""
    it = loop.iter
    assert (isinstance(it, ast.Call) and isinstance(it.func, ast.Attribute) and it.func.attr == "items"
            and isinstance(it.func.value, ast.Name)), f"{where}: the loop is not over TABLE.items()"
    table_name = it.func.value.id
    table = None
    for stmt in tree.body:
        targets = stmt.targets if isinstance(stmt, ast.Assign) else \
            [stmt.target] if isinstance(stmt, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == table_name for t in targets):
            table = stmt.value
    assert isinstance(table, ast.Dict), f"{where}: {table_name} is not a module-level dict literal"
    value_target = loop.target.elts[1]
    out = {}
    for key, value in zip(table.keys, table.values):
        name = ast.literal_eval(key)
        if default_arg is None:
            out[name] = None
        elif isinstance(value_target, ast.Name) and isinstance(default_arg, ast.Name) \
                and value_target.id == default_arg.id:
            out[name] = _default_value(tree, path, value)
        elif isinstance(value_target, ast.Tuple) and isinstance(default_arg, ast.Name) \
                and isinstance(value, ast.Tuple):
            index = [e.id if isinstance(e, ast.Name) else None for e in value_target.elts].index(default_arg.id)
            out[name] = _default_value(tree, path, value.elts[index])
        else:
            out[name] = Unknown(f"{where}: cannot follow the default through the loop")
    return out


def _wrapper_declarations(tree: ast.Module, path: Path, func: ast.FunctionDef, name_arg: ast.Name,
                          default_arg: ast.expr | None, where: str) -> dict:
    """A helper ``def _declare(self, name, default, ...): self.declare_parameter(name, default, ...)``:
    the literals of its calls (``self._declare("x", 1.0)``, or through ``p = self._declare``)."""
    params = [a.arg for a in func.args.args]
    shift = 1 if params and params[0] in ("self", "cls") else 0
    name_at = params.index(name_arg.id) - shift
    default_at = None
    if isinstance(default_arg, ast.Name) and default_arg.id in params:
        default_at = params.index(default_arg.id) - shift
    aliases = {func.name}
    for stmt in ast.walk(tree):
        if isinstance(stmt, ast.Assign) and (
                (isinstance(stmt.value, ast.Attribute) and stmt.value.attr == func.name)
                or (isinstance(stmt.value, ast.Name) and stmt.value.id == func.name)):
            aliases |= {t.id for t in stmt.targets if isinstance(t, ast.Name)}
    out = {}
    for call in ast.walk(tree):
        if not isinstance(call, ast.Call):
            continue
        f = call.func
        if not ((isinstance(f, ast.Attribute) and f.attr == func.name)
                or (isinstance(f, ast.Name) and f.id in aliases)):
            continue
        name = _arg(call, name_at, name_arg.id)
        assert isinstance(name, ast.Constant) and isinstance(name.value, str), \
            f"{path.name}:{call.lineno}: {func.name}(...) with a name that is no literal"
        default = _arg(call, default_at, params[default_at + shift]) if default_at is not None else None
        out[name.value] = None if default is None else _default_value(tree, path, default)
    assert out, f"{where}: {func.name} declares parameters but is never called with a literal name"
    return out


def declared_parameters(path: Path) -> dict:
    """{name: default (or Unknown)} of every declare_parameter in the source at ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    parents = {child: parent for parent in ast.walk(tree) for child in ast.iter_child_nodes(parent)}
    declared: dict = {}
    for call in ast.walk(tree):
        if not isinstance(call, ast.Call):
            continue
        func = call.func
        fname = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
        where = f"{path.name}:{call.lineno}"
        assert fname != "declare_parameters", f"{where}: declare_parameters is not read by this test; extend it"
        if fname != "declare_parameter":
            continue
        name_arg, default_arg = _arg(call, 0, "name"), _arg(call, 1, "value")
        if isinstance(name_arg, ast.Constant) and isinstance(name_arg.value, str):
            declared[name_arg.value] = None if default_arg is None else _default_value(tree, path, default_arg)
            continue
        assert isinstance(name_arg, ast.Name), f"{where}: declare_parameter({ast.unparse(name_arg)}, ...)"
        loop = _enclosing(parents, call, ast.For)
        if (loop is not None and isinstance(loop.target, ast.Tuple) and len(loop.target.elts) == 2
                and isinstance(loop.target.elts[0], ast.Name) and loop.target.elts[0].id == name_arg.id):
            declared.update(_loop_declarations(tree, path, loop, name_arg, default_arg, where))
            continue
        function = _enclosing(parents, call, ast.FunctionDef)
        assert function is not None and name_arg.id in [a.arg for a in function.args.args], \
            f"{where}: declare_parameter({name_arg.id}, ...): the name is neither a literal, a loop's key " \
            "nor an argument of a helper; extend this test"
        declared.update(_wrapper_declarations(tree, path, function, name_arg, default_arg, where))
    declared.update(_shared_helper_declarations(tree, path))
    return declared


#: cube_sorter_robot.node_main's helper: ``declare_read_only(node, name, default, ...)``.
SHARED_HELPER = "declare_read_only"


def _shared_helper_declarations(tree: ast.Module, path: Path) -> dict:
    """The literals of ``declare_read_only(self, "x", 1.0, ...)`` calls, also through
    ``p = functools.partial(declare_read_only, self)`` and then ``p("x", 1.0, ...)``, and the
    names of such calls in ``for name, (default, ...) in TABLE.items(): p(name, default, ...)``."""
    parents = {child: parent for parent in ast.walk(tree) for child in ast.iter_child_nodes(parent)}
    partials = set()
    for stmt in ast.walk(tree):
        if (isinstance(stmt, ast.Assign) and isinstance(stmt.value, ast.Call) and stmt.value.args
                and ast.unparse(stmt.value.func) in ("functools.partial", "partial")
                and ast.unparse(stmt.value.args[0]) == SHARED_HELPER and len(stmt.value.args) == 2):
            partials |= {t.id for t in stmt.targets if isinstance(t, ast.Name)}
    out = {}
    for call in ast.walk(tree):
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name):
            continue
        shift = 1 if call.func.id == SHARED_HELPER else 0 if call.func.id in partials else None
        if shift is None:
            continue
        name, default = _arg(call, shift, "name"), _arg(call, shift + 1, "default")
        loop = _enclosing(parents, call, (ast.For, ast.DictComp)) if isinstance(name, ast.Name) else None
        loop = loop.generators[0] if isinstance(loop, ast.DictComp) else loop   # {k: p(k, ...) for k, (...) in ...}
        if (loop is not None and isinstance(loop.target, ast.Tuple) and len(loop.target.elts) == 2
                and isinstance(loop.target.elts[0], ast.Name) and loop.target.elts[0].id == name.id):
            out.update(_loop_declarations(tree, path, loop, name, default, f"{path.name}:{call.lineno}"))
            continue
        assert isinstance(name, ast.Constant) and isinstance(name.value, str), \
            f"{path.name}:{call.lineno}: {SHARED_HELPER}(...) with a name that is no literal"
        out[name.value] = None if default is None else _default_value(tree, path, default)
    return out


def _flatten(prefix: str, tree: dict) -> dict:
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(name + ".", value))
        else:
            out[name] = value
    return out


def file_parameters(path: Path, node: str) -> dict:
    """{name: value} a params file gives ``node`` (its own section and ``/**``), checked for form."""
    doc = yaml.safe_load(path.read_text())
    assert isinstance(doc, dict) and doc, f"{path.name}: not a mapping of node names"
    values: dict = {}
    for key, section in doc.items():
        assert key in (node, f"/{node}", "/**"), \
            f"{path.name}: top-level key {key!r} is neither {node!r}, '/{node}' nor '/**'"
        assert isinstance(section, dict) and list(section) == ["ros__parameters"], \
            f"{path.name}: {key!r} must hold exactly 'ros__parameters'"
        params = section["ros__parameters"]
        assert isinstance(params, dict) and params, f"{path.name}: {key}.ros__parameters is empty or no mapping"
        values.update(_flatten("", params))
    return values


def _same_type(value, default) -> bool:
    if isinstance(default, list):
        return isinstance(value, list) and all(type(v) is type(default[0]) for v in value) if default \
            else isinstance(value, list)
    return type(value) is type(default)


def test_every_node_has_a_params_file():
    missing = [n for n in NODES if not (PARAMS_DIR / f"{n}.yaml").is_file()]
    assert not missing, f"config/params lacks {', '.join(m + '.yaml' for m in missing)}"
    extra = sorted(p.name for p in PARAMS_DIR.glob("*.yaml") if p.stem not in NODES)
    assert not extra, f"config/params has files of no node: {extra}"


def test_the_declarations_are_read():
    # the reader itself: literal names, a loop over a table, a helper, and defaults of every kind
    robot = declared_parameters(node_source("robot_node"))
    assert robot["publish_rate_hz"] == 50.0 and robot["viewer"] is False and robot["scene_file"] == ""
    planner = declared_parameters(node_source("planner_node"))
    assert planner["slot_layers"] == 1 and planner["order_metric"] == "row_sum" and "cell_file" in planner
    camera = declared_parameters(node_source("camera_node"))
    assert camera["device"] == "0" and camera["camera_info_file"] == ""
    coordinator = declared_parameters(node_source("coordinator_node"))
    assert {"cell_file", "run_name", "report_dir", "speed_scale", "photo_timeout_s", "move_timeout_s",
            "exit_when_done", "max_photos"} <= set(coordinator)


@pytest.mark.parametrize("node", NODES)
def test_params_file_names_declared_parameters_with_their_types(node):
    path = PARAMS_DIR / f"{node}.yaml"
    source = node_source(node)
    declared = declared_parameters(source)
    assert declared, f"{source}: no declare_parameter found"
    values = file_parameters(path, node)
    text = path.read_text()
    rel = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    for name, value in values.items():
        if name in RCLPY_PARAMETERS:
            assert type(value) is RCLPY_PARAMETERS[name], f"{rel}: {name} must be a {RCLPY_PARAMETERS[name]}"
            continue
        assert name in declared, (f"{rel}: {name!r} is not a parameter of {node} "
                                  f"({source.relative_to(ROOT)} declares {sorted(declared)})")
        default = declared[name]
        assert not isinstance(default, Unknown), f"{rel}: cannot check the type of {name}: {default.why}"
        if default is not None:
            assert _same_type(value, default), (
                f"{rel}: {name} = {value!r} is a {type(value).__name__}, but {node} declares it "
                f"with the default {default!r} ({type(default).__name__}); rclpy would refuse it")
        leaf = name.rsplit(".", 1)[-1]
        line = next((ln for ln in text.splitlines() if re.match(rf"\s*{re.escape(leaf)}\s*:", ln)), "")
        assert "#" in line, f"{rel}: {name} has no comment on its line (unit and meaning)"


def test_sort_cubes_loads_the_files_and_sets_only_per_run_parameters():
    script = (ROOT / "scripts" / "sort_cubes.sh").read_text()
    for node in NODES:
        assert f'--params-file "$P/{node}.yaml"' in script, f"sort_cubes.sh does not load {node}.yaml"
    in_files = set()
    for node in NODES:
        in_files |= set(file_parameters(PARAMS_DIR / f"{node}.yaml", node))
    set_by_p = set(re.findall(r"-p\s+([A-Za-z_][\w.]*):=", script))
    doubled = sorted((set_by_p & in_files) - SCRIPT_OPTIONS)
    assert not doubled, f"sort_cubes.sh sets {doubled} with -p although config/params sets them"


@pytest.mark.parametrize("node", NODES)
def test_rcl_loads_the_file_as_the_node_would(node):
    # the real parser (rcl's, behind --params-file), and rclpy's type check at declaration
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    path = PARAMS_DIR / f"{node}.yaml"
    declared = declared_parameters(node_source(node))
    values = file_parameters(path, node)
    context = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context)
    try:
        probe = Node(node, context=context)
        try:
            for name, value in values.items():
                if name in RCLPY_PARAMETERS:
                    got = probe.get_parameter(name).value
                else:
                    got = probe.declare_parameter(name, declared[name]).value
                assert got == value, f"{path.name}: rcl read {name} = {got!r}, the file says {value!r}"
        finally:
            probe.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
