"""The face layer's imports run one way (the order of the ``safetime_env.cli`` docstring),
the core and the agents never import the face, and no face module imports another module's
private name.

Read from the source (every import, also those inside functions), so a lazy import that
closes a cycle fails here as much as a top-level one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from safetime_env import comms, experiments, patrol_v0

PACKAGE = Path(__file__).resolve().parents[1] / "safetime_env"

#: The face modules, bottom to top: a module may import only face modules of a lower rank.
RANKS = {
    "outputs": 0, "progress": 0, "report": 0,
    "experiments": 1,
    "grid": 2,
    "evaluation": 3, "figures": 3, "distributed": 3, "scaling": 3, "video": 3,
    "ablation": 4,
    "training": 5,
    "rllib": 6,
    "cli": 7,
    "__main__": 8,
}


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """``(module, names)`` of every import in ``path``, modules as ``safetime_env.x.y``."""
    package = "safetime_env" + "".join(f".{p}" for p in path.relative_to(PACKAGE).parent.parts)
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            names = [alias.name for alias in node.names]
            if node.module is None:  # from . import x: the submodules x
                out += [(f"{module}.{n}", []) for n in names]
            else:
                out.append((module, names))
    return out


def _face(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "safetime_env" and len(parts) > 1 and parts[1] in RANKS else None


@pytest.mark.parametrize("name", sorted(RANKS))
def test_face_modules_import_only_lower_face_modules(name):
    higher = sorted({f for m, _ in _imports(PACKAGE / f"{name}.py") if (f := _face(m)) and RANKS[f] >= RANKS[name]})
    assert higher == [], f"safetime_env.{name} imports {higher}, which are not below it"


#: What the core (every top-level module without a rank) may take from the face: the atomic
#: file writer, which the renderer's screenshots share with the face's outputs.
CORE_MAY_IMPORT = {"outputs"}


def test_the_core_never_imports_the_face():
    # a module without a rank is core; a new face module importing the face fails here until
    # it is given a rank in RANKS
    for path in sorted(PACKAGE.glob("*.py")) + sorted((PACKAGE / "wrappers").glob("*.py")):
        if path.parent == PACKAGE and path.stem in RANKS:
            continue
        face = sorted({f for m, _ in _imports(path) if (f := _face(m))} - CORE_MAY_IMPORT)
        assert face == [], f"{path.relative_to(PACKAGE)} imports the face {face}: give it a rank in RANKS if it is face"


def test_the_agents_never_import_the_face():
    for path in sorted((PACKAGE / "agents").glob("*.py")):
        face = sorted({f for m, _ in _imports(path) if (f := _face(m))})
        assert face == [], f"agents/{path.name} imports the face: {face}"


@pytest.mark.parametrize("name", sorted(set(RANKS) - {"__main__"}) + ["agents/loading", "agents/base"])
def test_no_private_name_crosses_a_module_boundary(name):
    private = sorted(f"{m}.{n}" for m, names in _imports(PACKAGE / f"{name}.py") for n in names
                     if n.startswith("_") and m.startswith("safetime_env"))
    assert private == [], f"{name} imports private names: {private}"


@pytest.mark.parametrize("channel", [None, "default", {"kind": "bernoulli", "p": 0.3}])
def test_a_channel_argument_means_the_same_everywhere(channel):
    """``channel=None`` is a perfect link and ``"default"`` the env's default dropout in the
    env and in every face entry point: :func:`safetime_env.comms.make_channel` resolves both."""
    want = comms.make_channel(channel)
    assert patrol_v0.parallel_env(channel=channel).unwrapped.channel == want
    assert experiments.channel_model(channel) == want
    for fallback in (None, "safe_time"):  # bare and shielded
        assert experiments.patrol_env(experiments.make_env("corridor", fallback=fallback, channel=channel)).channel \
            == want


def test_the_env_default_channel_is_the_one_of_comms():
    # one definition: patrol_v0 re-exports comms's, and "default" is resolved by make_channel
    assert patrol_v0.DEFAULT_CHANNEL is comms.DEFAULT_CHANNEL
    assert patrol_v0.parallel_env().unwrapped.channel == comms.make_channel(comms.DEFAULT_CHANNEL)
