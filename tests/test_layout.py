"""The package's layout as docs/design.md states it: imports in one direction, a stage module per stage, every file mapped."""

import ast
import re
from pathlib import Path

from pipeline.core import specimen_files

REPO = Path(__file__).resolve().parents[1]
#: The subpackages, lowest first: a module may import from its own subpackage and those before it.
ORDER = ("core", "mesh", "anatomy", "dynamics", "inference", "report", "stages")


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
    # fit: the files of stage 06's fit/ and of the fit command's own folder (make runs it inside stage 06).
    assert stages == set(specimen_files.STAGE_COMMANDS) | {"fit"}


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


def edge_modules():
    """The edge of docs/design.md ("Errors: the edge and the kernels"): the paths its first paragraph lists."""
    design = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    section = design[design.index("\n## Errors: the edge and the kernels\n"):]
    paragraph = section[:section.index("\n\nEvery other module")]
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
