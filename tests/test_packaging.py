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
