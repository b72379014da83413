"""The import rule (prysm style): modules follow the data along the paper's Fig. 2, and a module
imports only modules of earlier stages. Numerics never import the runtime, the CLI or the web
viewer; nothing but the CLI imports the CLI: the studies are functions of their configs, and
their command lines live in ``gazelayer.cli.studies``."""

from __future__ import annotations

import ast
import pathlib

import gazelayer

PKG = pathlib.Path(gazelayer.__file__).parent

# stage rank of each top-level module or sub-package; an import must go to a strictly lower rank
# (or stay inside its own module / sub-package).
RANK = {
    "linop": 0,
    "timing": 0,
    "opcache": 0,
    "heap": 0,  # glibc's heap kept for the numerics' temporaries (mallopt): imports nothing of ours
    "checks": 0,
    "inputs": 0,  # the one opener of input files (issue 30): imports errors only
    "errors": -1,
    "atomic": -1,
    "optics": 1,
    "cost": 1.5,  # right after optics: what a call will allocate, from the sizes the numerics use
    "tracking": 2,
    "time_cost": 2.5,  # what a call will take in seconds: measures scene building, used by render on
    "scene": 2,
    "focus": 3,
    "fusion": 3.5,  # right after focus: strategies over its sets
    "render": 3,
    "layers": 4,
    "align": 4,
    "metrics": 4,
    "hardware": 4,
    "panel_aligned": 5,
    "decompose": 6,
    "decide": 6.5,  # the frame planner's deciding half: reading -> target -> plan, no pixels
    "certify": 6.5,  # right after decompose: the convergence certificate of its fits (issue 26)
    "planner": 7,
    "displays": 8,
    "calibrate": 9,
    "runtime": 10,
    "evaluate": 10,
    "bench": 11,
    "web": 12,
    "cli": 13,  # with its shared vocabulary (cli.options) and the studies' command lines (cli.studies)
}

#: modules ranked on their own inside a sub-package
_OWN_RANK: set[str] = set()


def _top(path: pathlib.Path) -> str:
    rel = path.relative_to(PKG)
    dotted = ".".join(rel.with_suffix("").parts)
    return dotted if dotted in _OWN_RANK else rel.parts[0].removesuffix(".py")


def _name(dotted: str, names=()) -> set[str]:
    """Ranked names an import of ``gazelayer.<dotted>`` (``from ... import names``) refers to."""
    found = set()
    for n in names or ("",):
        full = f"{dotted}.{n}".strip(".")
        own = next((o for o in _OWN_RANK if full == o or full.startswith(o + ".")), None)
        found.add(own or dotted.split(".")[0])
    return found


def _imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("gazelayer."):
                    found |= _name(a.name.removeprefix("gazelayer."))
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("gazelayer."):
                found |= _name(node.module.removeprefix("gazelayer."), [a.name for a in node.names])
            elif node.level == 0 and node.module == "gazelayer":
                found.update(a.name for a in node.names)
            elif node.level == 1 and path.parent == PKG and node.module:
                found.add(node.module.split(".")[0])
            elif node.level == 2 and node.module:
                found.add(node.module.split(".")[0])
    return found


def test_every_module_has_a_rank():
    tops = {_top(p) for p in PKG.rglob("*.py") if p.name != "__init__.py" or p.parent != PKG}
    tops.discard("__main__")
    missing = sorted(t for t in tops if t not in RANK)
    assert not missing, f"add these modules to RANK in {__file__}: {missing}"


def test_imports_follow_the_pipeline():
    bad = []
    for path in PKG.rglob("*.py"):
        if path.parent == PKG and path.name in ("__init__.py", "__main__.py"):
            continue
        me = _top(path)
        for other in _imports(path):
            if other == me or other == "__version__":
                continue
            if other not in RANK:
                bad.append(f"{path.relative_to(PKG)} imports unknown module {other}")
            elif RANK[other] >= RANK[me]:
                bad.append(f"{path.relative_to(PKG)} (rank {RANK[me]}) imports {other} (rank {RANK[other]})")
    assert not bad, "\n".join(bad)


def test_the_studies_know_no_parser():
    """Issue 29 part 5: ``gazelayer.evaluate`` imports nothing from ``gazelayer.cli`` and defines no
    command line; every study's command line is a module of ``gazelayer.cli.studies``."""
    studies = PKG / "evaluate"
    bad = [
        p.name for p in studies.rglob("*.py") if "cli" in _imports(p) or "def register_cli" in p.read_text()
    ]
    assert not bad, f"evaluate modules with a command line: {bad}"
    import gazelayer.cli.studies as pkg

    lines = {p.stem for p in pathlib.Path(pkg.__file__).parent.glob("[!_]*.py")}
    assert lines == {"contrast", "diffraction", "fixations", "init_order", "quality", "resolution", "runtime"}
    assert all(hasattr(__import__(f"gazelayer.evaluate.{n}", fromlist=["_"]), "__all__") for n in lines)


def test_library_builds_figures_without_pyplot():
    """Library code draws on ``matplotlib.figure.Figure``: no ``pyplot`` (global figure state) and no
    ``matplotlib.use`` (the backend is the application's choice)."""
    bad = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [f"{node.module}.{a.name}" for a in node.names]
            if any(n.startswith("matplotlib.pyplot") for n in names):
                bad.append(f"{path.relative_to(PKG)} imports matplotlib.pyplot")
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "use"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "matplotlib"
            ):
                bad.append(f"{path.relative_to(PKG)} calls matplotlib.use")
    assert not bad, "\n".join(bad)


def test_one_layer_enum():
    """``layers`` and ``align`` speak of the same two layers (``optics.Layer``)."""
    from gazelayer import align, layers, optics

    assert align.Layer is layers.Layer is optics.Layer
