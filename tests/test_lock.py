"""The lock (requirements.lock) that scripts/main.sh and .ci/run install from pins every
dependency the pyproject declares, within the pyproject's ranges, exactly once."""

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _lock() -> dict:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            m = re.fullmatch(r"([A-Za-z0-9_.-]+)==([^\s;]+)", line.strip())
            assert m, f"requirements.lock: not an exact pin: {line!r}"
            name = canonicalize_name(m[1])
            assert name not in pins, f"requirements.lock pins {name} twice"
            pins[name] = m[2]
    return pins


def test_the_lock_pins_every_declared_dependency_within_its_range():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = list(project["dependencies"])
    for extra in ("test", "mjx", "video", "warp"):  # what main.sh and .ci/run install (warp: its warp-lang)
        declared += project["optional-dependencies"][extra]
    pins = _lock()
    for text in declared:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == "mujoco-warp":  # a wheel of its own in CI (the [warp-diff] build), not a registry pin
            continue
        assert name in pins, f"{req.name} is installed by main.sh or CI but not pinned in requirements.lock"
        assert req.specifier.contains(pins[name], prereleases=True), f"{req.name}=={pins[name]} is outside {req.specifier}"


def test_main_and_ci_install_through_the_lock():
    for script in ("scripts/main.sh", ".ci/run"):
        installs = [line for line in (ROOT / script).read_text().splitlines()
                    if re.search(r"pip install .*-e ", line)]
        assert installs and all("-c requirements.lock" in line for line in installs), script
