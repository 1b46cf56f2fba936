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
                targets = [f"drinsgen.{n}" for n in names if n not in ("__version__", "DATA_VERSION")]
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
