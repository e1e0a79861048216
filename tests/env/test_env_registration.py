"""Registration of bulletdrive/LaneKeeping-v0: both spellings of gymnasium.make work, and `import bulletdrive`
stays light (no Gymnasium, numpy, torch or PyBullet until they are needed)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_bulletdrive_is_light():
    heavy = ("gymnasium", "numpy", "torch", "pybullet", "cv2", "casadi")
    got = _run(f"import sys, bulletdrive; print([m for m in {heavy!r} if m in sys.modules])")
    assert got == "[]"


@pytest.mark.parametrize("code", [
    # bulletdrive first (isort's order), then Gymnasium: registered the moment Gymnasium is imported
    "import bulletdrive\nimport gymnasium\nprint(gymnasium.spec('bulletdrive/LaneKeeping-v0').entry_point)",
    # Gymnasium first, then bulletdrive: registered at import
    "import gymnasium\nimport bulletdrive\nprint(gymnasium.spec('bulletdrive/LaneKeeping-v0').entry_point)",
])
def test_import_registers_the_environment(code):
    assert _run(code).splitlines()[-1] == "bulletdrive.env.lane_keeping:LaneKeepingEnv"


def test_make_with_the_module_prefix_imports_bulletdrive():
    code = ("import gymnasium\nenv = gymnasium.make('bulletdrive:bulletdrive/LaneKeeping-v0', agents=0)\n"
            "print(env.spec.id, type(env.unwrapped).__name__)")
    assert _run(code).splitlines()[-1] == "bulletdrive/LaneKeeping-v0 LaneKeepingEnv"
