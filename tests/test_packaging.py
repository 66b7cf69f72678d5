"""The wheel a user installs: the URDF ships inside it, and the console script is declared."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        check=True,
        timeout=300,
    )
    (path,) = out.glob("dqlqr-*.whl")
    return zipfile.ZipFile(path)


def test_wheel_ships_the_urdf_and_both_packages(wheel):
    names = set(wheel.namelist())
    assert "dqlqr/urdf/comau_smart_six.urdf" in names
    assert "dqlqr/robot/kinematics.py" in names and "dqlqr_cli/app.py" in names
    urdf = wheel.read("dqlqr/urdf/comau_smart_six.urdf").decode()
    assert urdf == (ROOT / "urdf" / "comau_smart_six.urdf").read_text()


def test_wheel_declares_the_console_script(wheel):
    (entry,) = [n for n in wheel.namelist() if n.endswith("entry_points.txt")]
    assert "dqlqr = dqlqr_cli.app:main" in wheel.read(entry).decode()


def test_installed_package_finds_the_comau_outside_the_source_tree(tmp_path):
    """Run from another folder: the URDF is found through the package, not the checkout."""
    code = (
        "import math, dqlqr; r = dqlqr.load_robot('comau_smart_six'); "
        "print(' '.join(f'{x:.9f}' for x in r.pose([0, 0, -math.pi/2, 0, math.pi/2, 0])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    values = [float(x) for x in out.stdout.split()]
    expected = [0, 0, 1, 0, 0, -0.5375, 0, 0.398535]
    assert values == pytest.approx(expected, abs=1e-9)


def _constraints_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "constraints", ROOT / "scripts" / "constraints.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(
    bool(__import__("os").environ.get("DQLQR_UNPINNED")),
    reason=".ci/latest: the newest releases, reported by scripts/constraints.py diff",
)
def test_the_suite_runs_on_the_pinned_versions() -> None:
    """What this suite runs on is what constraints.txt pins: every distribution installed here
    that it names at its pinned version, and every requirement of the project and its test, dev
    and docs extras pinned (so a fresh machine's `pip install -c constraints.txt` gets CI's)."""
    from importlib import metadata

    from packaging.requirements import Requirement

    tool = _constraints_module()
    pins, have = tool.pinned(), tool.installed()
    moved = {n: (pins[n], have[n]) for n in pins.keys() & have.keys() if pins[n] != have[n]}
    assert not moved, f"installed versions differ from constraints.txt: {moved}"
    env = {"python_version": "3.11", "sys_platform": "linux", "platform_system": "Linux"}
    unpinned = []
    for text in metadata.requires("dqlqr") or []:
        req = Requirement(text)
        marker = str(req.marker or "")
        extras = {e for e in ("test", "dev", "docs") if f'extra == "{e}"' in marker}
        if req.marker is not None and not extras:
            if "extra ==" in marker or not req.marker.evaluate(env):
                continue
        if tool.canonical(req.name) != "dqlqr" and tool.canonical(req.name) not in pins:
            unpinned.append(req.name)
    assert not unpinned, f"requirements not in constraints.txt: {unpinned}"


def test_the_readme_commands_and_ci_install_the_pinned_versions() -> None:
    """The README's test command is .ci/run's last line, and every install of the README and of
    .ci/run takes constraints.txt (one set of versions for users, developers and CI)."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = [line for line in readme.splitlines()[:20] if line.startswith("python3 -m venv")]
    assert len(commands) == 2
    assert ci.rstrip().splitlines()[-1] == commands[1]
    installs = [
        line
        for text in (readme, ci)
        for line in text.splitlines()
        if "pip install" in line and "-e " in line and not line.lstrip().startswith("#")
    ]
    assert len(installs) >= 5
    for line in installs:
        for part in line.split("&&"):
            if "pip install" in part and "-e " in part:
                assert "-c constraints.txt" in part, line
