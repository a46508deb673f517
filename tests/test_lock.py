"""requirements/lock.txt is what `make` installs, and it agrees with pyproject.toml.

The lock pins every package of the extras that the Makefile installs (its ``EXTRAS`` line)
and of the build system (the package is built without isolation, with the lock's
setuptools); each pin must satisfy the range that pyproject.toml asks for, so that a lock
left behind after a change of pyproject.toml fails here instead of installing something
the package does not declare.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

if sys.version_info >= (3, 11):
    import tomllib
else:  # the dev extra installs tomli there
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"


def parse_lock(text: str) -> dict[str, Version]:
    """``{canonical name: pinned version}`` of a pip-compile output (hashes, comments and
    options skipped); a requirement that is not an exact pin is an error."""
    pins: dict[str, Version] = {}
    logical = re.sub(r"\\\n", " ", text)  # join the backslash continuations
    for line in logical.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or line.startswith("-"):
            continue
        line = re.sub(r"\s--hash=\S+", "", line).strip()
        req = Requirement(line)
        (spec,) = req.specifier  # exactly one specifier: ==version
        assert spec.operator == "==", f"the lock must pin exact versions, got {line!r}"
        name = canonicalize_name(req.name)
        assert name not in pins, f"{name} is pinned twice"
        pins[name] = Version(spec.version)
    return pins


def makefile_extras() -> list[str]:
    match = re.search(r"^EXTRAS\s*:?=\s*(\S+)\s*$", (ROOT / "Makefile").read_text(), re.M)
    assert match, "the Makefile names the extras it installs on one EXTRAS line"
    return match.group(1).split(",")


def declared_requirements() -> list[tuple[str, Requirement]]:
    """(where, requirement) of everything make installs: the dependencies, the Makefile's
    extras and the build system."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    out = [("dependencies", Requirement(r)) for r in project["project"]["dependencies"]]
    optional = project["project"]["optional-dependencies"]
    for extra in makefile_extras():
        assert extra in optional, f"the Makefile installs extra {extra!r}, which pyproject.toml does not declare"
        out += [(f"extra {extra}", Requirement(r)) for r in optional[extra]]
    out += [("build-system", Requirement(r)) for r in project["build-system"]["requires"]]
    return out


@pytest.fixture(scope="module")
def pins() -> dict[str, Version]:
    return parse_lock(LOCK.read_text())


def test_every_declared_requirement_is_pinned_within_its_range(pins):
    problems = []
    for where, req in declared_requirements():
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue  # e.g. tomli on Python < 3.11: not for the lock's interpreter
        name = canonicalize_name(req.name)
        if name not in pins:
            problems.append(f"{req} ({where}) is not in the lock")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req} ({where}) but the lock pins {pins[name]}")
    assert not problems, ("requirements/lock.txt disagrees with pyproject.toml (run `make lock`):\n"
                          + "\n".join(problems))


def test_lock_holds_the_cpu_torch_and_no_cuda_packages(pins):
    cuda = sorted(n for n in pins if n.startswith("nvidia-") or n == "triton")
    assert not cuda, f"the lock pulls a CUDA build of torch: {cuda} (see requirements/constraints.in)"
    assert pins["torch"].local == "cpu", f"torch must be the CPU build, the lock pins {pins['torch']}"


def test_lock_is_for_the_running_interpreter():
    want = re.search(r"with Python (\d+)\.(\d+)", LOCK.read_text())
    assert want, "pip-compile's header names the interpreter the lock was made with"
    assert tuple(map(int, want.groups())) == sys.version_info[:2]


def test_parse_lock_refuses_ranges_and_duplicates():
    lock = "a==1.0 \\\n    --hash=sha256:00\n    # via b\nB_c==2\n"
    assert parse_lock(lock) == {"a": Version("1.0"), "b-c": Version("2")}
    with pytest.raises(AssertionError, match="exact"):
        parse_lock("a>=1.0\n")
    with pytest.raises(AssertionError, match="twice"):
        parse_lock("a==1.0\nA==1.0\n")


@pytest.mark.skipif(not (Path(sys.prefix) / ".installed-stamp").exists(),
                    reason="runs in the venv that `make` built (its .installed-stamp), whose contents it checks")
def test_the_venv_make_built_holds_exactly_the_lock(pins):
    # only the venv's site-packages: the working tree may hold a build's egg-info meanwhile
    site = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    installed = {canonicalize_name(d.metadata["Name"]): Version(d.version) for d in metadata.distributions(path=site)}
    installed.pop("safetime-env")  # the package itself, installed editable beside the lock
    installed.pop("pip", None)     # the venv's own installer, not a dependency
    # the lock's installer, uv, is pinned in the Makefile's bootstrap file (not a dependency)
    pins = {**pins, **parse_lock((ROOT / "requirements" / "bootstrap.txt").read_text())}
    differ = sorted(f"{n}: installed {installed.get(n)}, locked {pins.get(n)}"
                    for n in set(pins) | set(installed) if installed.get(n) != pins.get(n))
    assert not differ, "the venv is not the lock:\n" + "\n".join(differ)
