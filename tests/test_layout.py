"""The package's layout as docs/design.md states it: imports in one direction, a stage module per stage, every file mapped."""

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
    assert stages == set(specimen_files.STAGE_COMMANDS)


def test_the_readme_layout_names_every_module():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    layout = readme[readme.index("## Layout"):]
    block = layout[layout.index("```"):layout.index("```", layout.index("```") + 3)]
    named = set(re.findall(r"([a-z_0-9]+\.py)", block))
    missing = [str(path.relative_to(REPO)) for path, _ in modules()
               if path.name != "__init__.py" and path.name not in named]
    assert not missing, f"not in the README's layout: {missing}"
