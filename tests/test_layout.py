"""The layout's rules (docs/architecture.md), checked on the source: which package may import which, no
import circles, no private names taken from another module, and one owner for every constant of the
paper (`lerobot_forge.spec`). tests/test_real_path_no_sim.py checks the same at run time, with the
simulator blocked."""

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {"lerobot_forge": "lerobot_forge", "gym_toolhit": "envs", "forge_datasets": "datasets_builders",
           "lerobot_policy_forge": "lerobot_policy_forge"}
# what each package may import of ours (the arrows of docs/architecture.md); lerobot_policy_forge: anything
MAY_IMPORT = {
    "lerobot_forge": ("lerobot_forge",),
    "gym_toolhit": ("gym_toolhit", "lerobot_forge.spec", "lerobot_forge.keypoint_sampling"),
    "forge_datasets": ("forge_datasets", "gym_toolhit", "lerobot_forge"),
    "lerobot_policy_forge": tuple(FOLDERS),
}
# what a robot without the simulator runs: none of it may import gym_toolhit or mujoco, even lazily
REAL_PATH = ["lerobot_forge", "forge_datasets.convert_real", "forge_datasets.tracking"]


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in FOLDERS.items():
        for f in sorted((REPO / folder).rglob("*.py")):
            parts = f.relative_to(REPO / folder).with_suffix("").parts
            name = ".".join((pkg, *parts)).removesuffix(".__init__")
            out[name] = f
    return out


MODULES = modules()


def imports(name: str) -> list[tuple[str, list[str], int]]:
    """(module, names, line) of every import in module `name`, at any depth, relative ones resolved."""
    f = MODULES[name]
    package = name if f.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(f.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            names = [a.name for a in node.names]
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in MODULES]  # `from pkg import module`
            out += [(s, [], node.lineno) for s in subs]
            rest = [n for n in names if f"{base}.{n}" not in MODULES]
            if rest or not subs:
                out.append((base, rest, node.lineno))
    return out


def ours(module: str) -> str | None:
    """The module of ours that an import names (its longest known prefix), else None."""
    parts = module.split(".")
    for i in range(len(parts), 0, -1):
        if ".".join(parts[:i]) in MODULES:
            return ".".join(parts[:i])
    return None


def graph() -> dict[str, set[str]]:
    return {m: {t for imp, _, _ in imports(m) if (t := ours(imp)) and t != m} for m in MODULES}


def test_each_package_imports_only_what_the_architecture_allows():
    bad = []
    for m in MODULES:
        pkg = m.split(".")[0]
        for imp, _, line in imports(m):
            target = ours(imp)
            if target and not any(target == a or target.startswith(a + ".") for a in MAY_IMPORT[pkg]):
                bad.append(f"{MODULES[m].relative_to(REPO)}:{line} imports {target}")
    assert not bad, "imports against docs/architecture.md:\n" + "\n".join(bad)


def test_no_import_circles():
    g = graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))
    for v in g:
        if v not in index:
            visit(v)
    assert not cycles, f"modules importing each other (directly or around a circle): {cycles}"


def test_no_module_takes_another_modules_private_names():
    bad = [f"{MODULES[m].relative_to(REPO)}:{line} imports {n} from {imp}"
           for m in MODULES for imp, names, line in imports(m) if ours(imp) and ours(imp) != m
           for n in names if n.startswith("_") and n != "__version__"]
    assert not bad, "private names used across modules (make them public where they are defined):\n" + "\n".join(bad)


def closure(roots: list[str]) -> set[str]:
    g, seen = graph(), set()
    todo = [m for m in MODULES if any(m == r or m.startswith(r + ".") for r in roots)]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += g[m]
    return seen


def test_the_real_robot_path_imports_no_simulator():
    path = closure(REAL_PATH)
    assert "forge_datasets.convert_real" in path and "forge_datasets.tracking.online" in path
    bad = [f"{m} imports {imp}" for m in sorted(path) for imp, _, _ in imports(m)
           if imp.split(".")[0] in ("gym_toolhit", "mujoco")]
    bad += [m for m in path if m.startswith("gym_toolhit")]
    assert not bad, f"the real-robot path reaches the simulator: {bad}"


SPEC = MODULES["lerobot_forge.spec"]


def spec_constants() -> dict[str, object]:
    out = {}
    for node in ast.parse(SPEC.read_text()).body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name) and node.targets[0].id.isupper():
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                out[node.targets[0].id] = None  # computed from other constants
    return out


CONSTANTS = spec_constants()
# names that meant one of spec's constants before it existed (a second copy under an old name)
OLD_NAMES = {"BUILD_FORMAT", "SEEN", "UNSEEN", "FORMAT_VERSION"}


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "lerobot_forge.spec"))
def test_no_second_copy_of_a_constant(module):
    """Every other module imports spec's names: none assigns one of them (or an old name for one) at
    module level, spells a feature key as a string, or lists three or more of the tools by hand."""
    tree = ast.parse(MODULES[module].read_text())
    bad = []
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        for t in targets:
            if isinstance(t, ast.Name) and (t.id in CONSTANTS or t.id in OLD_NAMES):
                bad.append(f"line {node.lineno}: {t.id} = ... (import it from lerobot_forge.spec)")
    keys = {v for k, v in CONSTANTS.items() if isinstance(v, str) and k.startswith(("OBS_", "KEYPOINTS_"))}
    tools = set(CONSTANTS["TOOLS"])
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and node.value in keys:
            bad.append(f"line {node.lineno}: the feature key {node.value!r} spelled out (use lerobot_forge.spec's name)")
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            names = [e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
            if len([n for n in names if n in tools]) >= 3:
                bad.append(f"line {node.lineno}: a list of tools {names} (use spec.TOOLS / SEEN_TOOLS / UNSEEN_TOOLS)")
    assert not bad, f"{MODULES[module].relative_to(REPO)}:\n" + "\n".join(bad)


def test_every_package_folder_is_installed():
    """pyproject's `packages` lists every folder of ours that holds an __init__.py (a subpackage left out
    works in the editable checkout and is missing from the wheel)."""
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {m for m, f in MODULES.items() if f.name == "__init__.py"}
    assert folders <= listed, f"add {sorted(folders - listed)} to [tool.setuptools] packages in pyproject.toml"
