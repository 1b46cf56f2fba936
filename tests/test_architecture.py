"""The floor plan holds: each room imports only from the rooms below it, never a private
name of another module, and the kernels are reached through their stage only."""

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: a room may import from the rooms listed before it, and from the few top-level modules
#: every room may use: ``drinsgen.backend`` (the one door to the kernels, which imports
#: nothing at module level), ``drinsgen.conf`` (the configuration tree) and ``drinsgen.cli``
#: (the commands' one-line errors, shared by drinsgen and drinseval)
SHARED = ("drinsgen.backend", "drinsgen.conf", "drinsgen.cli")
ORDER = ["model", "kernels", "io", "truth", "estimation", "detection", "evaluate", "top"]
#: the rooms that may call a kernel (the stage that owns it)
KERNEL_USERS = {"truth", "estimation", "detection", "kernels", "top"}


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
#: lanes in registers)
EXCEPTIONS = {"drinsgen/kernels/filter_covariance.py:_run_tile": 350,
              "drinsgen/kernels/filter_sqrt.py:_run_tile_sqrt": 336}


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


#: the names of the implementations (drinsgen.backend's backends, the filter's forms)
IMPLEMENTATION_NAMES = {"compiled", "torch", "covariance", "square_root"}


def test_no_stage_resolves_or_branches_on_its_implementation():
    """``backend`` × ``filter.form`` are resolved once, in the configuration
    (:mod:`drinsgen.implementation`), into what each stage runs: no stage calls a resolver,
    and none compares a value with an implementation's name to choose its code."""
    wrong = []
    for module, path, is_package in modules():
        if room_of(module) == "top":
            continue
        for target, names in imports(module, path, is_package):
            wrong += [f"{module} imports {n}" for n in names if n in ("resolve_backend", "resolve_form")]
            if target == "drinsgen.implementation":
                wrong.append(f"{module} imports drinsgen.implementation")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                for side in [node.left, *node.comparators]:
                    if isinstance(side, ast.Constant) and side.value in IMPLEMENTATION_NAMES:
                        wrong.append(f"{module}:{node.lineno} compares with {side.value!r}")
            elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) \
                    in ("resolve_backend", "resolve_form"):
                wrong.append(f"{module}:{node.lineno} calls {node.func.id if hasattr(node.func, 'id') else node.func.attr}")
    assert not wrong, "\n".join(wrong)


#: the stages' doors: the modules through which a stage is used by the next one (or by the
#: top), whose public functions say what each argument is (issue #33)
DOOR_MODULES = (
    "drinsgen/backend.py", "drinsgen/implementation.py", "drinsgen/pipeline.py",
    "drinsgen/truth/__init__.py", "drinsgen/truth/error_state.py", "drinsgen/truth/strapdown.py",
    "drinsgen/truth/steps.py", "drinsgen/truth/noise.py", "drinsgen/truth/mechanisation.py",
    "drinsgen/truth/unmodelled.py",
    "drinsgen/estimation/filter.py", "drinsgen/estimation/forms.py",
    "drinsgen/estimation/covariance_form.py", "drinsgen/estimation/square_root_form.py",
    "drinsgen/estimation/filter_kernel.py", "drinsgen/estimation/calibration.py",
    "drinsgen/estimation/diagnosis.py", "drinsgen/estimation/glr.py",
    "drinsgen/detection/__init__.py", "drinsgen/detection/base.py", "drinsgen/detection/offline.py",
    "drinsgen/detection/observations.py", "drinsgen/detection/settings.py",
    "drinsgen/io/storage.py", "drinsgen/io/data.py", "drinsgen/io/manifest.py",
    "drinsgen/io/digest.py", "drinsgen/io/definitions.py",
    "drinsgen/model/nominal.py", "drinsgen/model/scenario.py", "drinsgen/model/attitude.py",
    "drinsgen/model/batched.py", "drinsgen/model/streams.py",
)
#: a numpydoc "Parameters" section: the heading, then its underline
PARAMETERS_SECTION = re.compile(r"^Parameters\n-{3,}$", re.MULTILINE)
#: the one accepted shorthand, for a twin (an override, or the other implementation of one
#: signature) of a documented function
SAME_PARAMETERS = re.compile(r"^Parameters (and returns )?as :(meth|func):`[\w.~]+`", re.MULTILINE)


def is_property(node: ast.FunctionDef) -> bool:
    """A property's getter, setter or deleter (``@property``, ``@x.setter``, …)."""
    for d in node.decorator_list:
        if getattr(d, "id", None) in ("property", "cached_property") \
                or getattr(d, "attr", None) in ("setter", "deleter", "getter", "cached_property"):
            return True
    return False


def documented_names(doc: str | None):
    """The argument names a docstring's numpydoc "Parameters" section describes (an entry
    ``a, b : type`` names two; ``*args`` alone on its line one), or None without a section.
    The shorthand :data:`SAME_PARAMETERS` counts as naming every argument."""
    if not doc:
        return None
    if SAME_PARAMETERS.search(doc):
        return ...
    found = PARAMETERS_SECTION.search(doc)
    if not found:
        return None
    names = set()
    for line in doc[found.end():].split("\n")[1:]:
        if re.match(r"^[A-Z][a-z]+$", line):  # the next section's heading
            break
        entry = re.match(r"^(\*{0,2}\w+(?:, \*{0,2}\w+)*)\s*(?::|$)", line)
        if entry:
            names.update(n.strip().lstrip("*") for n in entry.group(1).split(","))
    return names


def arguments(node: ast.FunctionDef, is_method: bool) -> list[str]:
    """The names of ``node``'s arguments but ``self``/``cls`` (a staticmethod has neither)."""
    a = node.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    static = any(getattr(d, "id", None) == "staticmethod" for d in node.decorator_list)
    if is_method and not static:
        names = names[1:]
    return names + [x.arg for x in (a.vararg, a.kwarg) if x is not None]


def undocumented(node: ast.FunctionDef, is_method: bool, *docstrings) -> str | None:
    """Why ``node``'s docstrings (the first that has a section counts) fall short: no
    Parameters section, or one that leaves arguments out; None if they do not."""
    for doc in docstrings:
        names = documented_names(doc)
        if names is ...:
            return None
        if names is not None:
            missing = [n for n in arguments(node, is_method) if n not in names]
            return f"Parameters leaves out {', '.join(missing)}" if missing else None
    return "no Parameters section"


def test_the_doors_document_their_parameters():
    """Every public function of a door, and every public method of a door's public class
    (``__init__`` and ``__call__`` included; a class may document ``__init__``'s arguments
    in its own docstring), that takes an argument has a numpydoc "Parameters" section that
    names each of its arguments."""
    wrong = []
    for rel in DOOR_MODULES:
        tree = ast.parse((ROOT / rel).read_text())
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if not node.name.startswith("_") and arguments(node, False):
                    why = undocumented(node, False, ast.get_docstring(node))
                    if why:
                        wrong.append(f"{rel}:{node.lineno} {node.name}: {why}")
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                for item in node.body:
                    if not isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                        continue
                    if item.name.startswith("_") and item.name not in ("__init__", "__call__"):
                        continue
                    if is_property(item) or not arguments(item, True):
                        continue
                    docs = [ast.get_docstring(item)]
                    if item.name == "__init__":
                        docs.append(ast.get_docstring(node))
                    why = undocumented(item, True, *docs)
                    if why:
                        wrong.append(f"{rel}:{item.lineno} {node.name}.{item.name}: {why}")
    assert not wrong, f"{len(wrong)} short of a Parameters section:\n" + "\n".join(wrong)


# ------------------------------------------------------------------ conf/ holds only what differs
def _section_classes():
    """Config section (dotted) → the settings dataclass that owns its defaults."""
    from drinsgen.detection.settings import Chi2Settings, CusumSettings, GlrSettings
    from drinsgen.estimation.diagnosis import DiagnosisSettings
    from drinsgen.estimation.filter import FilterSettings
    from drinsgen.io.storage import StoreSettings
    from drinsgen.model.faults import FaultScenario
    from drinsgen.model.imu import ImuGrade
    from drinsgen.model.observation import ObservationNoise
    from drinsgen.model.realism import ErrorSources
    from drinsgen.model.rotation import RotationSettings
    from drinsgen.model.scenario import InitialErrors, SimSettings
    from drinsgen.model.trajectory import ShipMotion
    return {"imu": ImuGrade, "rotation": RotationSettings, "trajectory": ShipMotion,
            "faults": FaultScenario, "realism": ErrorSources, "filter": FilterSettings,
            "diagnosis": DiagnosisSettings, "observation": ObservationNoise,
            "store": StoreSettings, "initial": InitialErrors, "sim": SimSettings,
            "detection.chi2": Chi2Settings, "detection.cusum": CusumSettings,
            "detection.glr": GlrSettings}


def _tuples(value):
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def _field_is_default(cls, key: str, value) -> bool:
    """Whether ``value`` given for field ``key`` builds the same ``cls`` field as its default
    (through the class's own conversion: ``threshold: 100`` is the default 12 × 100.0)."""
    try:
        built = cls(**{key: _tuples(value)})
    except (TypeError, ValueError):
        return False
    return getattr(built, key) == getattr(cls(), key)


def redundant_values(tree: dict, section: str, top_defaults: dict) -> list[str]:
    """The dotted keys of ``tree`` (a preset's content, at package ``section``; "" for the
    global package) whose value is its default: a settings dataclass's field default, or,
    for a top-level key of no dataclass, the primary config's (or schema's) value."""
    import dataclasses
    from drinsgen.model.scenario import Scenario
    classes = _section_classes()
    # the observation's installation fields are the scenario's (drinsgen.schema)
    borrowed = {"observation": {"mounting_deg": Scenario, "lever_arm_m": Scenario}}
    out = []
    for key, value in tree.items():
        if key in ("defaults", "hydra"):
            continue
        path = f"{section}.{key}" if section else key
        if path in classes or (isinstance(value, dict) and any(c.startswith(path + ".") for c in classes)):
            out += redundant_values(value or {}, path, top_defaults)
        elif section in classes:
            cls = classes[section]
            names = {f.name for f in dataclasses.fields(cls)}
            owner = cls if key in names else borrowed.get(section, {}).get(key)
            assert owner is not None, f"{path}: not a field of {cls.__name__}"
            if _field_is_default(owner, key, value):
                out.append(path)
        elif not section and key in top_defaults and top_defaults[key] == value:
            out.append(path)
    return out


def _equal_leaves(tree: dict, defaults: dict, prefix: str = "") -> list[str]:
    """The dotted keys of ``tree`` whose value is that of ``defaults`` (a schema's, ``???``
    being no default)."""
    out = []
    for key, value in tree.items():
        if key not in defaults or key in ("defaults", "hydra"):
            continue
        if isinstance(value, dict) and isinstance(defaults[key], dict):
            out += _equal_leaves(value, defaults[key], f"{prefix}{key}.")
        elif value == defaults[key] and value != "???":
            out.append(prefix + key)
    return out


def _yaml(path):
    import yaml
    text = path.read_text()
    return (yaml.safe_load(text) or {}), "@package _global_" in text


def test_no_conf_value_repeats_its_default():
    """Each setting is declared once: the dataclasses own the defaults (drinsgen.schema
    derives the schema's from them) and conf/ presets hold only what differs. A group's
    preset is its section; a ``_global_`` preset and the primary config place their keys
    themselves. A top-level key (no dataclass) must differ from conf/config.yaml's value."""
    from omegaconf import OmegaConf

    from drinsgen.detection.app import DetectConfig
    from drinsgen.evaluate.app import EvaluateConfig
    from drinsgen.schema import Config
    conf = ROOT / "conf"
    primary, _ = _yaml(conf / "config.yaml")
    top = {k: v for k, v in primary.items() if not isinstance(v, dict)}
    top["detectors"] = Config().detectors
    found = [f"conf/config.yaml: {k}" for k in redundant_values(primary, "", {"detectors": top["detectors"]})]
    for path in sorted(conf.glob("*/*.yaml")):
        tree, is_global = _yaml(path)
        section = "" if is_global else path.parent.name
        found += [f"{path.relative_to(ROOT)}: {k}" for k in redundant_values(tree, section, top)]
    # the other commands' primary configs against their schemas' defaults
    for name, schema in (("detect.yaml", DetectConfig), ("evaluate.yaml", EvaluateConfig)):
        tree, _ = _yaml(conf / name)
        defaults = OmegaConf.to_container(OmegaConf.structured(schema), enum_to_str=True)
        found += [f"conf/{name}: {k}" for k in _equal_leaves(tree, defaults)]
    assert found == [], "conf/ values equal to their defaults (leave them to the dataclass):\n" + "\n".join(found)


def test_the_default_check_finds_a_repeated_default():
    """The check above on hand-built presets: a default written out is found, whatever its
    spelling (an int for a float, one threshold for twelve), a changed value is not."""
    top = {"duration_h": 3.0}
    tree = {"filter": {"forgetting": 0.95, "weakening": 4.0}, "diagnosis": {"threshold": 100},
            "detection": {"chi2": {"window_s": 120}}, "observation": {"lever_arm_m": [0, 0, 0]},
            "duration_h": 3.0, "seed": 1}
    assert sorted(redundant_values(tree, "", top)) == [
        "detection.chi2.window_s", "diagnosis.threshold", "duration_h", "filter.forgetting",
        "observation.lever_arm_m"]
    assert redundant_values({"threshold": [100.0] * 11 + [50.0]}, "diagnosis", top) == []
    assert redundant_values({"sequence": ["Z+"]}, "rotation", top) == []
