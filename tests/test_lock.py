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
        text = (ROOT / script).read_text()
        assert "bash scripts/install.sh" in text, script  # the one installer
        assert not re.search(r"pip install .*-e ", text), script
    installs = [line for line in (ROOT / "scripts/install.sh").read_text().splitlines()
                if re.search(r"pip install .*-e ", line)]
    assert installs and all("-c requirements.lock" in line for line in installs)


def test_a_changed_lock_is_installed_again(tmp_path):
    """install.sh skips only when the stamp of the lock, the pyproject and the extras matches."""
    import shutil
    import subprocess

    for name in ("requirements.lock", "pyproject.toml"):
        shutil.copy(ROOT / name, tmp_path / name)
    (tmp_path / "scripts").mkdir()
    script = (ROOT / "scripts/install.sh").read_text()
    # the same script with pip and python replaced by a recorder: what it would install, not an install
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "pip").write_text('#!/bin/sh\necho "pip $*" >> "$LOG"\n')
    (fake / "python").write_text("#!/bin/sh\nexit 0\n")
    for f in fake.iterdir():
        f.chmod(0o755)
    venv = tmp_path / ".venv" / "bin"
    venv.mkdir(parents=True)
    (venv / "python").symlink_to(fake / "python")
    (venv / "activate").write_text(f'export PATH="{fake}:$PATH"\n')
    (tmp_path / "scripts/install.sh").write_text(script)
    log = tmp_path / "log"
    env = {"PATH": "/usr/bin:/bin", "LOG": str(log)}

    def install(extras="test"):
        log.unlink(missing_ok=True)
        subprocess.run(["bash", "scripts/install.sh", extras], cwd=tmp_path, env=env, check=True)
        return log.read_text() if log.exists() else ""

    assert "-c requirements.lock -e .[test]" in install()  # first install
    assert install() == ""  # the same lock: nothing
    assert "-e .[test,mjx]" in install("test,mjx")  # other extras: again
    with open(tmp_path / "requirements.lock", "a") as f:
        f.write("six==1.16.0\n")
    assert "-c requirements.lock" in install("test,mjx")  # a changed lock: again
