"""The floor plan holds: each room imports only from the rooms below it, never a private
name of another module, and the kernels are reached through their stage only."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: a room may import from the rooms listed before it, and from the few top-level modules
#: every room may use: ``drinsgen.backend`` (the one door to the kernels, which imports
#: nothing at module level), ``drinsgen.conf`` (the configuration tree) and ``drinsgen.cli``
#: (the commands' one-line errors, shared by drinsgen and drinseval)
SHARED = ("drinsgen.backend", "drinsgen.conf", "drinsgen.cli")
ORDER = ["model", "kernels", "io", "truth", "estimation", "detection", "evaluate", "top"]
#: the rooms that may call a kernel (the stage that owns it)
KERNEL_USERS = {"truth", "estimation", "kernels", "top"}


def room_of(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "drinsgen":
        return None
    if len(parts) > 1 and parts[1] in ORDER:
        return parts[1]
    return "top"


def modules():
    for path in sorted((ROOT / "drinsgen").rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        yield ".".join(rel.parts).removesuffix(".__init__"), path, path.name == "__init__.py"
    for path in sorted((ROOT / "evaluate").rglob("*.py")):
        rel = path.relative_to(ROOT / "evaluate").with_suffix("")
        name = ".".join(("drinsgen", "evaluate") + rel.parts).removesuffix(".__init__")
        yield name, path, path.name == "__init__.py"


def imports(module: str, path: pathlib.Path, is_package: bool):
    """(imported module, imported names) of every import statement, absolute."""
    tree = ast.parse(path.read_text())
    package = module if is_package else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def test_rooms_import_only_from_the_rooms_below():
    wrong = []
    for module, path, is_package in modules():
        room = room_of(module)
        for target, names in imports(module, path, is_package):
            if not target:
                continue
            if target == "drinsgen":  # "from drinsgen import pipeline": judge each module named
                targets = [f"drinsgen.{n}" for n in names if n not in ("__version__", "DATA_VERSION", "DATA_VERSION_SINCE")]
            elif target.count(".") == 1 and target.split(".")[1] in ORDER:
                # "from drinsgen.model import earth" names a room's module: judge by the module
                targets = [f"{target}.{n}" for n in names]
            else:
                targets = [target]
            for target in targets:
                if target in SHARED:
                    continue
                other = room_of(target)
                if other is None or other == room:
                    continue
                if ORDER.index(other) > ORDER.index(room):
                    wrong.append(f"{module} imports {target}")
                if other == "kernels" and room not in KERNEL_USERS:
                    wrong.append(f"{module} calls the kernels ({target})")
    assert not wrong, "\n".join(wrong)


def test_no_private_name_crosses_a_module():
    wrong = []
    for module, path, is_package in modules():
        for target, names in imports(module, path, is_package):
            if target and target.startswith("drinsgen"):
                wrong += [f"{module} imports {target}.{n}" for n in names
                          if n.startswith("_") and n != "__version__"]
    assert not wrong, "\n".join(wrong)


def resolved_imports(module: str, path: pathlib.Path, is_package: bool, known: set):
    """The project modules ``module`` imports anywhere in it (deferred imports inside
    functions included: a deferred import hides a circle, it does not remove it), each
    ``from package import name`` read as the module ``package.name`` where there is one."""
    for target, names in imports(module, path, is_package):
        if not target or not target.startswith("drinsgen"):
            continue
        named = [f"{target}.{n}" for n in names if f"{target}.{n}" in known]
        yield from named or [target]


def test_no_import_circle():
    """No two modules reach each other through their imports (packages' ``__init__`` left
    out: a package re-exporting its modules is not a circle)."""
    found = list(modules())
    known = {m for m, _, _ in found}
    packages = {m for m, _, is_package in found if is_package}
    graph = {m: {t for t in resolved_imports(m, p, pkg, known) if t in known and t not in packages}
             for m, p, pkg in found if not pkg}
    circles, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                circles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert not circles, "\n".join(circles)


#: the limits a reader can hold: a module of at most 800 lines, a function of at most 150
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 800, 150
#: grandfathered, with the size they may not exceed: the compiled filter's two tile loops
#: (one written-out Numba loop per form: every step's sums inline, so that Numba keeps the
#: lanes in registers), and the eager filter module, which the step-object split of issue
#: #33 is to cut into model, covariance and square-root steps
EXCEPTIONS = {"drinsgen/kernels/filter_covariance.py:_run_tile": 350,
              "drinsgen/kernels/filter_sqrt.py:_run_tile_sqrt": 336, "drinsgen/estimation/filter.py": 834}


def test_modules_and_functions_stay_readable():
    wrong = []
    for root in ("drinsgen", "evaluate"):
        for path in sorted((ROOT / root).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            src = path.read_text()
            lines = src.count("\n")
            if lines > EXCEPTIONS.get(rel, MAX_MODULE_LINES):
                wrong.append(f"{rel}: {lines} lines (at most {EXCEPTIONS.get(rel, MAX_MODULE_LINES)})")
            for node in ast.walk(ast.parse(src)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    key = f"{rel}:{node.name}"
                    limit = EXCEPTIONS.get(key, MAX_FUNCTION_LINES)
                    if node.end_lineno - node.lineno + 1 > limit:
                        wrong.append(f"{key}: {node.end_lineno - node.lineno + 1} lines (at most {limit})")
    assert not wrong, "\n".join(wrong)


def test_every_module_says_what_it_exports():
    """Each module (packages and ``__main__`` aside) has an ``__all__``, and every name in it
    is bound at the module's top level."""
    wrong = []
    for module, path, is_package in modules():
        if is_package or module.endswith("__main__"):
            continue
        tree = ast.parse(path.read_text())
        bound, exported = set(), None
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                bound.add(node.name)
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                bound.update((a.asname or a.name).split(".")[0] for a in node.names)
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    for n in ast.walk(t):
                        if isinstance(n, ast.Name):
                            bound.add(n.id)
                            if n.id == "__all__":
                                exported = [e.value for e in node.value.elts]
        if exported is None:
            wrong.append(f"{module}: no __all__")
        else:
            wrong += [f"{module}: __all__ names {n!r}, which it does not bind"
                      for n in exported if n not in bound]
    assert not wrong, "\n".join(wrong)
