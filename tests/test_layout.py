"""The package's layout as docs/design.md states it: imports in one direction and without cycles, a lazy import
only where docs/design.md's table of import costs says why, a stage module per stage, every file mapped, thin
stage modules and short functions.

The imports are read here, with :mod:`ast`, from every module of the package (``pipeline/*.py``: the command
line, the cohort, the cluster; ``pipeline/*/*.py``: the subpackages), not through the package's own reader.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

from pipeline.core import specimen_files

REPO = Path(__file__).resolve().parents[1]
#: The subpackages, lowest first: a module may import from its own subpackage and those before it.
ORDER = ("core", "mesh", "anatomy", "dynamics", "inference", "report", "stages")
#: A stage module reads files, calls kernels and writes files: at most this many lines (issue 23).
STAGE_MODULE_LINES = 250
#: A function, its docstring excluded, at most this many lines (issue 23).
FUNCTION_LINES = 80
#: The modules over the subpackages: they run the commands, and may import any module of the package lazily.
DISPATCHERS = ("pipeline.cli", "pipeline.cohort")
#: What a function-level import's comment starts with; it goes on the import's line, or on the line above a group.
LAZY = "# lazy:"


def dotted(path):
    """``pipeline/core/files.py`` -> ``pipeline.core.files``; a package's ``__init__.py`` -> the package."""
    parts = path.with_suffix("").relative_to(REPO).parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_files():
    """Every module of the package: ``pipeline/*.py`` and ``pipeline/*/*.py``, each package's ``__init__`` too."""
    return sorted((REPO / "pipeline").glob("*.py")) + sorted((REPO / "pipeline").glob("*/*.py"))


def imports(path):
    """Every import statement of a module: (the names it imports, the module(s) it imports from, line number,
    inside a function?).

    ``from .x import a`` names ``pkg.x`` and ``pkg.x.a`` (a module or a name; :func:`package_modules` keeps the
    modules), from ``pkg.x``, resolved against the module's package; ``import a, b`` names and is from a and b.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = dotted(path).split(".") if path.name == "__init__.py" else dotted(path).split(".")[:-1]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                names = [alias.name for alias in child.names]
                found.append((names, names, child.lineno, inside))
            elif isinstance(child, ast.ImportFrom):
                base = package[: len(package) - child.level + 1] if child.level else []
                module = ".".join(base + ([child.module] if child.module else []))
                names = [module] + [f"{module}.{alias.name}" for alias in child.names]
                found.append((names, [module], child.lineno, inside))
            visit(child, inside)

    visit(tree, False)
    return found


MODULES = {dotted(path): path for path in module_files()}


def package_modules(names):
    """The names that are modules of the package (not names inside one, nor other packages)."""
    return {name for name in names if name in MODULES}


def graph(top_level_only=True):
    """Module -> the package's modules it imports (at its top level only, or anywhere)."""
    return {
        name: {
            m
            for names, _, _, inside in imports(path)
            if not (top_level_only and inside)
            for m in package_modules(names)
            if m != name
        }
        for name, path in MODULES.items()
    }


def cycle(edges):
    """One import cycle of ``edges`` as a list of modules (first == last), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for target in sorted(edges.get(node, ())):
            if state.get(target) == "open":
                return stack[stack.index(target) :] + [target]
            if target not in state:
                found = visit(target)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_reader_sees_the_command_line_and_the_cohort():
    assert {"pipeline.cli", "pipeline.cohort", "pipeline.cluster", "pipeline.__main__"} <= set(MODULES)
    assert "pipeline.core.threads" in graph()["pipeline.cli"]
    assert "pipeline.core.threads" in graph()["pipeline.cohort"]
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None


def test_subpackages_import_in_one_direction():
    upward = []
    for name, targets in graph(top_level_only=False).items():
        parts = name.split(".")
        if len(parts) < 3:
            continue  # the command line, the cohort, the cluster: over every subpackage
        own = ORDER.index(parts[1])
        for target in targets:
            up = target.split(".")
            if len(up) == 2 and up[1] not in ORDER or len(up) > 2 and ORDER.index(up[1]) > own:
                upward.append(f"{name} imports {target}")
    assert not upward, upward


def test_no_import_cycle():
    found = cycle(graph())
    assert found is None, " -> ".join(found)
    found = cycle(graph(top_level_only=False))  # nor through an import inside a function (cli <-> cohort was one)
    assert found is None, " -> ".join(found)


def lazy_costs():
    """The modules of docs/design.md's table of import costs (its first column), which a function may import."""
    design = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    table = design[design.index("\n### Import costs\n") :]
    table = table[: table.index("\n#", 1)]
    return {
        m for row in table.splitlines() if row.startswith("| `") for m in re.findall(r"`([\w.*]+)`", row.split("|")[1])
    }


def allowed(module, table, importer):
    """A function-level import of ``module`` by ``importer`` is allowed: a module of the cost table (or inside one),
    or in a dispatcher, a module of the package (a command imports only its own)."""
    if importer in DISPATCHERS and module.split(".")[0] == "pipeline":
        return True
    return any(module == m or module.startswith(m + ".") for m in table)


def commented(lines, lineno):
    """The import on line ``lineno`` (1-based) carries a ``# lazy:`` comment: on its line, or on the line above
    the group of imports it is in."""
    if LAZY in lines[lineno - 1]:
        return True
    k = lineno - 2
    while k >= 0 and lines[k].strip().startswith(("from ", "import ")):
        k -= 1
    return k >= 0 and lines[k].strip().startswith(LAZY)


def test_every_function_level_import_says_its_measured_cost():
    table = lazy_costs()
    assert {"matplotlib", "mujoco", "distributed", "SALib"} <= table
    refused = []
    for name, path in MODULES.items():
        lines = path.read_text(encoding="utf-8").splitlines()
        for names, sources, lineno, inside in imports(path):
            where = f"{path.relative_to(REPO)}:{lineno}"
            for module in sources if inside else ():
                # from scipy import sparse: the module scipy, or the names scipy.sparse, in the table
                members = names[1:] if sources != names else []
                if not (allowed(module, table, name) or members and all(allowed(n, table, name) for n in members)):
                    refused.append(f"{where}: {module} is not in docs/design.md's table of import costs")
                elif not commented(lines, lineno):
                    refused.append(f"{where}: {module} without a '{LAZY}' comment (its measured cost)")
    assert not refused, "\n".join(refused)


def test_every_command_make_runs_has_its_stage_module():
    # <stage>_arguments.py: the arguments of a stage whose module holds its 250 lines without them.
    stages = {
        p.stem
        for p in (REPO / "pipeline" / "stages").glob("*.py")
        if p.stem != "__init__" and not p.stem.endswith("_arguments")
    }
    # fit: the files of stage 06's fit/ and of the fit command's own folder (make runs it inside stage 06);
    # export_file: export KIND -o FILE, the export command's file mode (make runs export --specimen).
    assert stages == set(specimen_files.STAGE_COMMANDS) | {"fit", "export_file"}


def layout_tree():
    """The paths of docs/design.md's layout tree (its first code block under "## Layout").

    Returns
    -------
    set of str
        Every name of the tree with its folders, relative to the repository (``pipeline/mesh/stl.py``,
        ``pipeline/core/seed_tables/``); a line may name several (``bode.py, time_plot.py``).
    """
    design = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    layout = design[design.index("\n## Layout\n") :]
    first = layout.index("```\n")
    block = layout[first + 4 : layout.index("```", first + 4)]
    paths, parents = set(), []  # parents: (indent, folder) of the enclosing folders
    for line in block.splitlines():
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        while parents and parents[-1][0] >= indent:
            parents.pop()
        prefix = "".join(folder for _, folder in parents)
        # a line holds its names (comma-separated), then two spaces, then what they are
        names = [n.strip() for n in re.split(r"\s{2,}", line.strip())[0].split(",")]
        for name in names:
            paths.add(prefix + name)
        folders = [n for n in names if n.endswith("/")]
        if len(folders) == 1 and len(names) == 1:
            parents.append((indent, folders[0]))
    return paths


def test_the_design_layout_names_every_module_in_its_place():
    named = layout_tree()
    modules = {
        str(path.relative_to(REPO))
        for path in (REPO / "pipeline").rglob("*.py")
        if path.name != "__init__.py" and "species_data" not in path.parts
    }
    folders = {
        str(path.relative_to(REPO)) + "/"
        for path in (REPO / "pipeline").iterdir()
        if path.is_dir() and (path / "__init__.py").exists()
    }
    missing = sorted((modules | folders) - named)
    assert not missing, f"not in docs/design.md's layout: {missing}"
    stale = sorted(p for p in named if p.startswith("pipeline/") and not (REPO / p).exists())
    assert not stale, f"named in docs/design.md's layout, not in the package: {stale}"


def function_lengths(path):
    """Every function of a file, nested ones and methods too, with its length.

    Returns
    -------
    dict
        ``"<path> <qualified name>"`` -> lines from ``def`` to the function's
        last line, its docstring's lines excluded (decorators not counted).
    """
    lengths = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = child.end_lineno - child.lineno + 1
                first = child.body[0]
                if (
                    isinstance(first, ast.Expr)
                    and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)
                ):
                    lines -= first.end_lineno - first.lineno + 1
                lengths[f"{path.relative_to(REPO)} {prefix}{child.name}"] = lines
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8"), str(path)), "")
    return lengths


def test_stage_modules_are_thin():
    long = {
        path.name: n
        for path in sorted((REPO / "pipeline" / "stages").glob("*.py"))
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > STAGE_MODULE_LINES
    }
    assert not long, f"stage modules over {STAGE_MODULE_LINES} lines (move the pure code to its subpackage): {long}"


def test_no_function_is_longer_than_80_lines():
    lengths = {}
    for path in sorted((REPO / "pipeline").rglob("*.py")):
        lengths.update(function_lengths(path))
    assert "pipeline/stages/check.py run_specimen" in lengths and "pipeline/dynamics/mjcf.py mjcf_text" in lengths
    long = {name: n for name, n in lengths.items() if n > FUNCTION_LINES}
    assert not long, f"functions over {FUNCTION_LINES} lines, docstring excluded (split them into named steps): {long}"


def test_a_command_imports_only_its_own_modules():
    """Parsing a command declares its arguments alone: no other command's stage module, no figure library."""
    code = (
        "import sys\nfrom pipeline.cli import build_parser\n"
        "build_parser().parse_args(['decimate', 'bone.stl', '-o', 'out'])\n"
        "print(' '.join(sorted(m for m in sys.modules if m.startswith(('pipeline.stages.', 'pipeline.cohort',"
        " 'matplotlib', 'mujoco', 'distributed', 'SALib')))))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert result.stdout.split() == ["pipeline.stages.decimate"]


def edge_modules():
    """The edge of docs/design.md ("Errors: the edge and the kernels"): the paths its first paragraph lists."""
    design = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    section = design[design.index("\n## Errors: the edge and the kernels\n") :]
    paragraph = section[: section.index("\n\nEvery other module")]
    listed = re.findall(r"`(pipeline/[\w/.]+)`", paragraph)
    edge = set()
    for name in listed:
        assert (REPO / name).exists(), f"docs/design.md names {name} as the edge; no such file"
        edge |= {str(p.relative_to(REPO)) for p in (REPO / name).glob("*.py")} if name.endswith("/") else {name}
    return edge


#: What makes a UserError: its class, and the edge's helpers that build one.
MAKERS = {"UserError", "blame", "as_user_error"}
#: A command-line flag in a message (``--units``), not a decrement or a rule.
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]+")


def _kernel_refusals(tree):
    """(line, what) of every UserError made, and every flag named in a raise, in a module's syntax tree."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None
            if name in MAKERS:
                found.append((node.lineno, f"{name}(...)"))
        if isinstance(node, ast.Raise):
            for part in ast.walk(node):
                if isinstance(part, ast.Constant) and isinstance(part.value, str) and FLAG.search(part.value):
                    found.append((node.lineno, f"raise naming {FLAG.search(part.value).group()}"))
    return found


def test_only_the_edge_raises_user_errors():
    """A kernel refuses in its own terms (ValueError, no flag); the edge of docs/design.md makes the UserError."""
    edge = edge_modules()
    assert {"pipeline/cli.py", "pipeline/stages/model.py", "pipeline/core/specimen.py"} <= edge
    offences = []
    for path in sorted((REPO / "pipeline").rglob("*.py")):
        name = str(path.relative_to(REPO))
        if name in edge:
            continue
        for line, what in _kernel_refusals(ast.parse(path.read_text(encoding="utf-8"))):
            offences.append(f"{name}:{line}: {what}")
    assert not offences, "kernels making UserErrors or naming flags (docs/design.md, Errors): " + "; ".join(offences)
