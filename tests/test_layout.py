"""The package's layout as docs/design.md states it.

Imports in one direction, a stage module per stage, every file mapped, thin
stage modules and short functions.
"""

import ast
import re
from pathlib import Path

from pipeline.core import specimen_files

REPO = Path(__file__).resolve().parents[1]
#: The subpackages, lowest first: a module may import from its own subpackage and those before it.
ORDER = ("core", "mesh", "anatomy", "dynamics", "inference", "report", "stages")
#: A stage module reads files, calls kernels and writes files: at most this many lines (issue 23).
STAGE_MODULE_LINES = 250
#: A function, its docstring excluded, at most this many lines (issue 23).
FUNCTION_LINES = 80
#: Functions let past FUNCTION_LINES for now. cli.build_parser: branch graph splits it (remove it here then).
LONG_FUNCTIONS = {"pipeline/cli.py build_parser"}


def modules():
    for path in sorted((REPO / "pipeline").glob("*/*.py")):
        yield path, "pipeline." + ".".join(path.with_suffix("").relative_to(REPO / "pipeline").parts)


def test_subpackages_import_in_one_direction():
    upward = []
    for path, dotted in modules():
        own = ORDER.index(path.parent.name)
        for name in specimen_files.imported_modules(dotted, lazy=True):
            parts = name.split(".")
            if len(parts) > 1 and parts[1] in ORDER and ORDER.index(parts[1]) > own:
                upward.append(f"{dotted} imports {name}")
    assert not upward, upward


def test_every_command_make_runs_has_its_stage_module():
    stages = {p.stem for p in (REPO / "pipeline" / "stages").glob("*.py") if p.stem != "__init__"}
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
    layout = design[design.index("\n## Layout\n"):]
    first = layout.index("```\n")
    block = layout[first + 4:layout.index("```", first + 4)]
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
    modules = {str(path.relative_to(REPO)) for path in (REPO / "pipeline").rglob("*.py")
               if path.name != "__init__.py" and "species_data" not in path.parts}
    folders = {str(path.relative_to(REPO)) + "/" for path in (REPO / "pipeline").iterdir()
               if path.is_dir() and (path / "__init__.py").exists()}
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
                if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                        and isinstance(first.value.value, str):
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
    long = {path.name: n for path in sorted((REPO / "pipeline" / "stages").glob("*.py"))
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > STAGE_MODULE_LINES}
    assert not long, f"stage modules over {STAGE_MODULE_LINES} lines (move the pure code to its subpackage): {long}"


def test_no_function_is_longer_than_80_lines():
    lengths = {}
    for path in sorted((REPO / "pipeline").rglob("*.py")):
        lengths.update(function_lengths(path))
    assert "pipeline/stages/check.py run_specimen" in lengths and "pipeline/dynamics/mjcf.py mjcf_text" in lengths
    long = {name: n for name, n in lengths.items() if n > FUNCTION_LINES and name not in LONG_FUNCTIONS}
    assert not long, f"functions over {FUNCTION_LINES} lines, docstring excluded (split them into named steps): {long}"
